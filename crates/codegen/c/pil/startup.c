/* Startup for QEMU mps2-an386 (Cortex-M4F): vector table, FPU enable, .data/.bss init, main(). */
#include <stdint.h>

extern uint32_t _sidata[], _sdata[], _edata[], _sbss[], _ebss[], _estack[]; /* from mps2_an386.ld */
int main(void);

void Reset_Handler(void);
void Default_Handler(void);

/* Unexpected exception or interrupt: park the CPU (visible as a hang in a debugger). */
void Default_Handler(void)
{
    for (;;) {
    }
}

/* The vector table: initial SP, then 15 system exceptions, then the AN386's 32 IRQs. */
typedef void (*handler_t)(void);
struct vector_table {
    uint32_t *initial_sp;
    handler_t handler[15 + 32];
};
#define D1 Default_Handler
#define D4 D1, D1, D1, D1
#define D32 D4, D4, D4, D4, D4, D4, D4, D4
__attribute__((section(".isr_vector"), used)) const struct vector_table vector_table = {
    _estack,
    {
        Reset_Handler, /* 1 Reset */
        D1, D1, D1,    /* 2 NMI, 3 HardFault, 4 MemManage */
        D1, D1,        /* 5 BusFault, 6 UsageFault */
        0, 0, 0, 0,    /* 7..10 reserved */
        D1, D1, 0,     /* 11 SVCall, 12 DebugMonitor, 13 reserved */
        D1, D1,        /* 14 PendSV, 15 SysTick */
        D32,           /* IRQ 0..31 */
    },
};

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

void Reset_Handler(void)
{
    uint32_t *src, *dst;

    /* FPU: CP10 and CP11 full access, before any floating-point instruction runs. */
    SCB_CPACR |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb" ::: "memory");

    /* .data: copy the load image; .bss: zero. */
    for (src = _sidata, dst = _sdata; dst < _edata;) *dst++ = *src++;
    for (dst = _sbss; dst < _ebss;) *dst++ = 0;

    (void)main();
    for (;;) {
    }
}
