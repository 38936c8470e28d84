/* levsim_pil: the generated controller as bare-metal firmware on QEMU mps2-an386 (Cortex-M4F).
 *
 * Serial protocol v1 on UART0 (the only link), all little-endian. Every frame is
 *   0xA5 0x5A, type u8, body, CRC-16/CCITT-FALSE of type + body as u16
 * (CRC: poly 0x1021, init 0xFFFF, not reflected, xorout 0; CRC("123456789") = 0x29B1).
 *   host -> target  0x01 ζ f32:     seq u32, flags u8 (bit0 end of run), ζ 6 x f32   34 bytes
 *                   0x02 ζ f64:     seq u32, flags u8,                   ζ 6 x f64   58 bytes
 *   target -> host  0x11 u f32:     seq u32 (the seq answered), u 4 x f32            25 bytes
 *                   0x12 u f64:     seq u32,                    u 4 x f64            41 bytes
 *                   (0x11 when levsim_real is float, 0x12 when it is double)
 *                   0x21 report:    steps u32, tick_sum u64, tick_min u32, tick_max u32,
 *                                   tick_hz u32, bad_frames u32                      33 bytes
 * Both ζ types are accepted whatever levsim_real is (C cast). Each ζ frame is answered by one
 * u frame; an end-of-run ζ (flags bit0) is answered by its u frame, then the report.
 * seq: the controller gets seq64 = seq32 (no wrap tracking): a run must stay below 2^32
 * ticks (~9.9 days at 5 kHz). A re-sent seq is answered with the same u (the controller's
 * return 0); a lower seq starts a new run (return 2, the controller resets itself).
 *
 * Receiver: rx[0..n) holds a candidate frame starting at 0xA5 0x5A. Bytes before a sync pair
 * are skipped silently. Unknown type, CRC mismatch: bad_frames++, drop the first sync byte
 * and rescan the bytes kept in rx. A CRC-valid ζ frame with a ζ that is not finite in
 * levsim_real (NaN, Inf, or for a float law an f64 that rounds to Inf) is consumed, counted
 * in bad_frames and never answered.
 *
 * Report: SysTick (processor clock = 25 MHz SYSCLK, 24-bit, free running) times
 * levsim_controller_step only (plus ~7 instructions of call setup); steps/ticks count the
 * calls that stepped the law (returned 1 or 2), not repeats. Under QEMU -icount shift=S one
 * instruction is 2^S ns, so instructions = ticks * 1e9 / (tick_hz * 2^S): 40 per tick at S=0,
 * 0.625 per tick at S=6. tick_min is 0 when steps is 0. The counters (bad_frames included)
 * restart after each report; a re-sent end-of-run ζ gets its answer and the same report again.
 * The controller state is kept across reports (only a seq going back resets it).
 */
#include <stdint.h>
#include <string.h>

#include "levsim_controller.h"

#ifndef LEVSIM_PIL_TICK_HZ
#define LEVSIM_PIL_TICK_HZ 25000000u /* mps2 SYSCLK: QEMU clocks the CPU and SysTick with it */
#endif

#define SYNC0 0xA5u
#define SYNC1 0x5Au
#define T_ZETA_F32 0x01u
#define T_ZETA_F64 0x02u
#define T_U_F32 0x11u
#define T_U_F64 0x12u
#define T_REPORT 0x21u
#define HDR_LEN 3 /* sync, sync, type */
#define CRC_LEN 2
#define ZETA_F32_BODY (4 + 1 + 6 * 4)
#define ZETA_F64_BODY (4 + 1 + 6 * 8)
#define REPORT_BODY (4 + 8 + 4 + 4 + 4 + 4)
#define RX_MAX (HDR_LEN + ZETA_F64_BODY + CRC_LEN) /* the longest host -> target frame */
#define FLAG_END_OF_RUN 0x01u
#define F32_OVERFLOW 0x1.ffffffp127 /* FLT_MAX + half an ulp: the least double that rounds to Inf */

#if LEVSIM_REAL_IS_FLOAT
#define T_U T_U_F32
#define U_SIZE 4
#else
#define T_U T_U_F64
#define U_SIZE 8
#endif
#define U_BODY (4 + 4 * U_SIZE)
typedef char levsim_real_size_check[sizeof(levsim_real) == U_SIZE ? 1 : -1];

/* ---- byte link: UART0, the CMSDK APB UART at 0x40004000 (QEMU: -serial tcp:...) ----
 * RX waits in WFI: the UART's RX interrupt (IRQ 0 on the AN385/AN386) is enabled but masked
 * by PRIMASK, so a received byte only wakes the core (no handler runs). An idle QEMU then
 * sleeps (with -icount: sleep=on) instead of spinning a host core on the status register.
 * TX is polled: QEMU's model sends each byte at once. */
#define REG32(addr) (*(volatile uint32_t *)(addr))
#define UART0_DATA REG32(0x40004000u)
#define UART0_STATE REG32(0x40004004u)     /* bit0 TX full, bit1 RX full */
#define UART0_CTRL REG32(0x40004008u)      /* bit0 TX enable, bit1 RX enable, bit3 RX interrupt */
#define UART0_INTSTATUS REG32(0x4000400Cu) /* bit1 RX interrupt, write 1 to clear */
#define UART0_BAUDDIV REG32(0x40004010u)
#define NVIC_ISER0 REG32(0xE000E100u)
#define NVIC_ICPR0 REG32(0xE000E280u)
#define UART0_RX_IRQ_BIT 0x1u /* IRQ 0 */

static void link_init(void)
{
    __asm__ volatile("cpsid i" ::: "memory"); /* PRIMASK: interrupts wake WFI, never taken */
    UART0_BAUDDIV = 217u; /* 25 MHz / 217 ~ 115200 baud; QEMU ignores the rate but wants >= 16 */
    UART0_CTRL = 0xBu;    /* TX and RX enabled, RX interrupt enabled */
    NVIC_ISER0 = UART0_RX_IRQ_BIT;
}
static uint8_t link_getc(void)
{
    uint8_t b;
    /* A byte arriving after the test leaves the IRQ pending, so WFI returns at once. */
    while (!(UART0_STATE & 0x2u)) __asm__ volatile("wfi" ::: "memory");
    b = (uint8_t)(UART0_DATA & 0xFFu);
    UART0_INTSTATUS = 0x2u; /* clear the RX interrupt, then its pending state in the NVIC; */
    NVIC_ICPR0 = UART0_RX_IRQ_BIT; /* a byte arriving meanwhile shows in UART0_STATE */
    return b;
}
static void link_write(const uint8_t *p, unsigned n)
{
    while (n--) {
        while (UART0_STATE & 0x1u) {
        }
        UART0_DATA = *p++;
    }
}

/* ---- SysTick: 24-bit down counter on the processor clock ---- */
#define SYST_CSR REG32(0xE000E010u) /* bit0 ENABLE, bit1 TICKINT, bit2 CLKSOURCE (1 = processor) */
#define SYST_RVR REG32(0xE000E014u)
#define SYST_CVR REG32(0xE000E018u)

static void systick_init(void)
{
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;   /* any write clears it; the counter reloads on the next tick */
    SYST_CSR = 0x5u; /* enabled, processor clock, no interrupt */
}

/* ---- CRC-16/CCITT-FALSE, table built at start-up ---- */
static uint16_t crc_table[256];
static void crc_init(void)
{
    unsigned i, k, c;
    for (i = 0; i < 256u; i++) {
        for (c = i << 8, k = 0; k < 8u; k++) c = (c & 0x8000u) ? (c << 1) ^ 0x1021u : c << 1;
        crc_table[i] = (uint16_t)c;
    }
}
static uint16_t crc16(const uint8_t *p, unsigned n)
{
    uint16_t c = 0xFFFFu;
    while (n--) c = (uint16_t)((c << 8) ^ crc_table[((c >> 8) ^ *p++) & 0xFFu]);
    return c;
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

/* Fills in sync, type and CRC around the body at f[3..3+body) and sends the frame. */
static void send_frame(uint8_t *f, uint8_t type, unsigned body)
{
    f[0] = SYNC0;
    f[1] = SYNC1;
    f[2] = type;
    put_le(f + HDR_LEN + body, crc16(f + 2, 1 + body), CRC_LEN);
    link_write(f, HDR_LEN + body + CRC_LEN);
}

/* Body length of a host -> target frame type, 0 if unknown. */
static unsigned body_len(uint8_t type)
{
    return type == T_ZETA_F32 ? ZETA_F32_BODY : type == T_ZETA_F64 ? ZETA_F64_BODY : 0u;
}

/* ζ of a ζ body (after seq and flags) as levsim_real; 0 if one is not finite in levsim_real. */
static int get_zeta(uint8_t type, const uint8_t *p, levsim_real zeta[6])
{
    int i;
    for (i = 0; i < 6; i++) {
        if (type == T_ZETA_F32) {
            uint32_t bits = (uint32_t)get_le(p + 4 * i, 4);
            float f;
            if (((bits >> 23) & 0xFFu) == 0xFFu) return 0; /* Inf or NaN */
            memcpy(&f, &bits, sizeof f);
            zeta[i] = (levsim_real)f;
        } else {
            uint64_t bits = get_le(p + 8 * i, 8);
            double d;
            if (((bits >> 52) & 0x7FFu) == 0x7FFu) return 0; /* Inf or NaN */
            memcpy(&d, &bits, sizeof d);
#if LEVSIM_REAL_IS_FLOAT
            if (d >= F32_OVERFLOW || d <= -F32_OVERFLOW) return 0; /* would round to Inf */
#endif
            zeta[i] = (levsim_real)d;
        }
    }
    return 1;
}

/* ---- run statistics (reset after each report) ---- */
static struct {
    uint64_t tick_sum;
    uint32_t steps, tick_min, tick_max, bad_frames;
} st;
static void stats_reset(void)
{
    memset(&st, 0, sizeof st);
    st.tick_min = 0xFFFFFFFFu;
}

static levsim_controller ctl;
static uint8_t report[HDR_LEN + REPORT_BODY + CRC_LEN];
static uint32_t report_seq;
static int have_report;

/* Serves one CRC-checked ζ frame (type, body); returns 0 if it was rejected (non-finite ζ). */
static int serve(uint8_t type, const uint8_t *in)
{
    uint8_t out[HDR_LEN + U_BODY + CRC_LEN];
    levsim_real zeta[6], u[4];
    uint32_t seq = (uint32_t)get_le(in, 4);
    uint8_t flags = in[4];
    uint32_t t0, t1, ticks;
    int i, rc;

    if (!get_zeta(type, in + 5, zeta)) return 0;

    /* Step the law, timed with SysTick (down counter: elapsed = t0 - t1 mod 2^24). */
    t0 = SYST_CVR;
    rc = levsim_controller_step(&ctl, (uint64_t)seq, zeta, u); /* seq64 = seq32, see above */
    t1 = SYST_CVR;
    ticks = (t0 - t1) & 0xFFFFFFu;
    if (rc != 0) {
        st.steps++;
        st.tick_sum += ticks;
        if (ticks < st.tick_min) st.tick_min = ticks;
        if (ticks > st.tick_max) st.tick_max = ticks;
    }

    /* Answer. */
    put_le(out + HDR_LEN, seq, 4);
    for (i = 0; i < 4; i++) {
#if LEVSIM_REAL_IS_FLOAT
        uint32_t bits;
#else
        uint64_t bits;
#endif
        memcpy(&bits, &u[i], sizeof bits);
        put_le(out + HDR_LEN + 4 + U_SIZE * i, bits, U_SIZE);
    }
    send_frame(out, T_U, U_BODY);

    /* End of run: report and reset the statistics (a re-sent end-of-run ζ gets the same report). */
    if (flags & FLAG_END_OF_RUN) {
        if (rc != 0 || !have_report || report_seq != seq) {
            uint8_t *b = report + HDR_LEN;
            put_le(b, st.steps, 4);
            put_le(b + 4, st.tick_sum, 8);
            put_le(b + 12, st.steps ? st.tick_min : 0u, 4);
            put_le(b + 16, st.tick_max, 4);
            put_le(b + 20, LEVSIM_PIL_TICK_HZ, 4);
            put_le(b + 24, st.bad_frames, 4);
            report_seq = seq;
            have_report = 1;
            stats_reset();
        }
        send_frame(report, T_REPORT, REPORT_BODY);
    }
    return 1;
}

int main(void)
{
    uint8_t rx[RX_MAX];
    unsigned n = 0, len, need;

    crc_init();
    stats_reset();
    levsim_controller_init(&ctl);
    link_init();
    systick_init();

    for (;;) {
        rx[n++] = link_getc();
        /* Scan rx[0..n): consume whole frames, drop one byte at a time otherwise. */
        while (n > 0) {
            if (rx[0] != SYNC0 || (n >= 2 && rx[1] != SYNC1)) goto drop; /* not a sync pair */
            if (n < HDR_LEN) break;
            len = body_len(rx[2]);
            if (len == 0) { /* unknown type */
                st.bad_frames++;
                goto drop;
            }
            need = HDR_LEN + len + CRC_LEN;
            if (n < need) break;
            if (crc16(rx + 2, 1 + len) != (uint16_t)get_le(rx + HDR_LEN + len, CRC_LEN)) {
                st.bad_frames++;
                goto drop;
            }
            if (!serve(rx[2], rx + HDR_LEN)) st.bad_frames++;
            n -= need; /* bytes after the frame stay for the next scan */
            memmove(rx, rx + need, n);
            continue;
        drop:
            memmove(rx, rx + 1, --n);
        }
    }
}
