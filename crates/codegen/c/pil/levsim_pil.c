/* levsim_pil: the generated controller as bare-metal firmware on QEMU mps2-an386 (Cortex-M4F).
 *
 * Serial protocol on UART0 (CMSDK APB UART, polled), all little-endian:
 *   host -> target: SensorDatagram (72 bytes, magic "LVZ1") + CRC-32 of those 72 bytes  = 76 bytes
 *   target -> host: CommandDatagram (44 bytes, magic "LVU1") + CRC-32 of those 44 bytes = 48 bytes
 *   target -> host, after answering an end-of-run ζ (flags bit 5):
 *     report: u32 "LVR1", u64 steps, u64 tick_sum, u32 tick_min, u32 tick_max, u32 tick_hz,
 *             u32 crc_errors, + CRC-32 of those 36 bytes                           = 40 bytes
 * CRC-32 is zlib's (reflected 0xEDB88320, init and xorout 0xFFFFFFFF).
 * The receiver syncs on "LVZ1"; on a CRC mismatch it drops the first byte and rescans.
 * SysTick (processor clock, 24-bit, free running) times levsim_controller_step only;
 * steps/ticks count the calls that stepped the law (returned 1 or 2), not repeats.
 */
#include <stdint.h>
#include <string.h>

#include "levsim_controller.h"

#ifndef LEVSIM_PIL_TICK_HZ
#define LEVSIM_PIL_TICK_HZ 25000000u /* mps2 SYSCLK: QEMU clocks the CPU and SysTick with it */
#endif

#define SENSOR_MAGIC 0x315A564Cu  /* "LVZ1" */
#define COMMAND_MAGIC 0x3155564Cu /* "LVU1" */
#define REPORT_MAGIC 0x3152564Cu  /* "LVR1" */
#define SENSOR_LEN 72
#define COMMAND_LEN 44
#define REPORT_LEN 36
#define FLAG_END_OF_RUN (1u << 5)

/* ---- hardware: UART0 and SysTick ---- */
#define REG32(addr) (*(volatile uint32_t *)(addr))
#define UART0_DATA REG32(0x40004000u)
#define UART0_STATE REG32(0x40004004u) /* bit0 TX full, bit1 RX full */
#define UART0_CTRL REG32(0x40004008u)  /* bit0 TX enable, bit1 RX enable */
#define UART0_BAUDDIV REG32(0x40004010u)
#define SYST_CSR REG32(0xE000E010u) /* bit0 ENABLE, bit1 TICKINT, bit2 CLKSOURCE (1 = processor) */
#define SYST_RVR REG32(0xE000E014u)
#define SYST_CVR REG32(0xE000E018u)

static void uart_init(void)
{
    UART0_BAUDDIV = 217u; /* 25 MHz / 217 ≈ 115200 baud; QEMU ignores the rate but wants ≥ 16 */
    UART0_CTRL = 0x3u;    /* TX and RX enabled, no interrupts */
}
static uint8_t uart_getc(void)
{
    while (!(UART0_STATE & 0x2u)) {
    }
    return (uint8_t)(UART0_DATA & 0xFFu);
}
static void uart_write(const uint8_t *p, unsigned n)
{
    while (n--) {
        while (UART0_STATE & 0x1u) {
        }
        UART0_DATA = *p++;
    }
}

static void systick_init(void)
{
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;   /* any write clears it; the counter reloads on the next tick */
    SYST_CSR = 0x5u; /* enabled, processor clock, no interrupt */
}

/* ---- CRC-32 (zlib), table built at start-up ---- */
static uint32_t crc_table[256];
static void crc_init(void)
{
    uint32_t i, c;
    int k;
    for (i = 0; i < 256u; i++) {
        for (c = i, k = 0; k < 8; k++) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[i] = c;
    }
}
static uint32_t crc32(const uint8_t *p, unsigned n)
{
    uint32_t c = 0xFFFFFFFFu;
    while (n--) c = crc_table[(c ^ *p++) & 0xFFu] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

/* ---- little-endian codec ---- */
static uint64_t get_le(const uint8_t *p, int n)
{
    uint64_t v = 0;
    while (n--) v = (v << 8) | p[n];
    return v;
}
static void put_le(uint8_t *p, uint64_t v, int n)
{
    int i;
    for (i = 0; i < n; i++, v >>= 8) p[i] = (uint8_t)(v & 0xFFu);
}

/* Appends the CRC-32 of buf[0..n) at buf[n] and sends n + 4 bytes. */
static void send_frame(uint8_t *buf, unsigned n)
{
    put_le(buf + n, crc32(buf, n), 4);
    uart_write(buf, n + 4);
}

/* ---- run statistics (reset after each report) ---- */
static struct {
    uint64_t steps, tick_sum;
    uint32_t tick_min, tick_max, crc_errors;
} st;
static void stats_reset(void)
{
    memset(&st, 0, sizeof st);
    st.tick_min = 0xFFFFFFFFu;
}

static levsim_controller ctl;
static uint8_t report[REPORT_LEN + 4];
static uint64_t report_seq;
static int have_report;

/* Answers one CRC-checked sensor frame; returns 0 if it was rejected (non-finite ζ). */
static int serve(const uint8_t *in)
{
    uint8_t out[COMMAND_LEN + 4];
    levsim_real zeta[6], u[4];
    uint64_t seq = get_le(in + 4, 8);
    uint32_t flags = (uint32_t)get_le(in + 68, 4);
    uint32_t t0, t1, ticks;
    int i, rc;

    for (i = 0; i < 6; i++) {
        uint64_t bits = get_le(in + 20 + 8 * i, 8);
        double z;
        if (((bits >> 52) & 0x7FFu) == 0x7FFu) return 0; /* Inf or NaN */
        memcpy(&z, &bits, sizeof z);
        zeta[i] = (levsim_real)z;
    }

    /* Step the law, timed with SysTick (down counter: elapsed = t0 - t1 mod 2^24). */
    t0 = SYST_CVR;
    rc = levsim_controller_step(&ctl, seq, zeta, u);
    t1 = SYST_CVR;
    ticks = (t0 - t1) & 0xFFFFFFu;
    if (rc != 0) {
        st.steps++;
        st.tick_sum += ticks;
        if (ticks < st.tick_min) st.tick_min = ticks;
        if (ticks > st.tick_max) st.tick_max = ticks;
    }

    /* Answer. */
    put_le(out, COMMAND_MAGIC, 4);
    put_le(out + 4, seq, 8);
    for (i = 0; i < 4; i++) {
        double d = (double)u[i];
        uint64_t bits;
        memcpy(&bits, &d, sizeof bits);
        put_le(out + 12 + 8 * i, bits, 8);
    }
    send_frame(out, COMMAND_LEN);

    /* End of run: report and reset the statistics (a re-sent end-of-run ζ gets the same report). */
    if (flags & FLAG_END_OF_RUN) {
        if (rc != 0 || !have_report || report_seq != seq) {
            put_le(report, REPORT_MAGIC, 4);
            put_le(report + 4, st.steps, 8);
            put_le(report + 12, st.tick_sum, 8);
            put_le(report + 20, st.steps ? st.tick_min : 0u, 4);
            put_le(report + 24, st.tick_max, 4);
            put_le(report + 28, LEVSIM_PIL_TICK_HZ, 4);
            put_le(report + 32, st.crc_errors, 4);
            put_le(report + REPORT_LEN, crc32(report, REPORT_LEN), 4);
            report_seq = seq;
            have_report = 1;
            stats_reset();
        }
        uart_write(report, REPORT_LEN + 4);
    }
    return 1;
}

int main(void)
{
    static const uint8_t magic[4] = {0x4C, 0x56, 0x5A, 0x31}; /* "LVZ1" */
    uint8_t rx[SENSOR_LEN + 4];
    unsigned n = 0;

    crc_init();
    stats_reset();
    levsim_controller_init(&ctl);
    uart_init();
    systick_init();

    /* Receive loop: rx[0..n) is always a prefix of a candidate frame starting with "LVZ1". */
    for (;;) {
        rx[n++] = uart_getc();
        while (n > 0 && memcmp(rx, magic, n < 4 ? n : 4) != 0) { /* skip to the next magic */
            memmove(rx, rx + 1, --n);
        }
        if (n < sizeof rx) continue;
        if (crc32(rx, SENSOR_LEN) == (uint32_t)get_le(rx + SENSOR_LEN, 4) && serve(rx)) {
            n = 0;
        } else { /* CRC mismatch (or non-finite ζ): drop the first byte, rescan */
            st.crc_errors++;
            memmove(rx, rx + 1, --n);
        }
    }
}
