/* Cortex-M4F start-up for the PIL board (QEMU MPS2 AN386): vector table, reset handler (.data copy, .bss zero,
 * stack painting, FPU on), default handlers. */
#include <stdint.h>

#include "board.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
extern int main(int argc, char **argv);

void Reset_Handler(void);
void Default_Handler(void);
void UART0RX_IRQHandler(void);
void UART1RX_IRQHandler(void);

#define N_IRQ 32
typedef void (*vector_t)(void);

__attribute__((section(".isr_vector"), used)) const vector_t g_vectors[16 + N_IRQ] = {
    (vector_t)(uintptr_t)&_estack,
    Reset_Handler,
    [2 ... 16 + N_IRQ - 1] = Default_Handler,
    [16 + PIL_UART_LINK_RX_IRQn] = UART0RX_IRQHandler,
    [16 + PIL_UART_IO_RX_IRQn] = UART1RX_IRQHandler,
};

/* paints the stack below the caller's frame; noinline so its own frame is the only one it does not paint */
__attribute__((noinline)) static void paint_stack(void)
{
    volatile uint32_t here = 0;
    uint32_t *top = (uint32_t *)((uintptr_t)&here & ~(uintptr_t)7u) - 16; /* leave this frame alone */
    for (uint32_t *p = &_sstack; p < top; p++) *p = PIL_STACK_PAINT;
}

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    paint_stack();
    SCB_CPACR |= 0xFu << 20; /* CP10, CP11 full access: FPU on */
    __asm volatile("dsb\n isb");
    (void)main(0, 0);
    for (;;) { /* the host ended the run (quit flag): QEMU is stopped from outside */
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}
