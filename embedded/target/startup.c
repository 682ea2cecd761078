/* Cortex-M4F start-up for the STM32F427: vector table, reset handler (.data copy, .bss zero, FPU on,
 * clocks), default handlers. The IWDG resets the MCU from any fault handler that hangs. */
#include <stdint.h>

#include "stm32f427.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(int argc, char **argv);
void bd_system_init(void);

void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void);
void SysTick_Handler(void);
void USART6_IRQHandler(void);

#define WEAK_ALIAS __attribute__((weak, alias("Default_Handler")))
void NMI_Handler(void) WEAK_ALIAS;
void MemManage_Handler(void) WEAK_ALIAS;
void BusFault_Handler(void) WEAK_ALIAS;
void UsageFault_Handler(void) WEAK_ALIAS;
void SVC_Handler(void) WEAK_ALIAS;
void DebugMon_Handler(void) WEAK_ALIAS;
void PendSV_Handler(void) WEAK_ALIAS;

#define N_IRQ 91
typedef void (*vector_t)(void);

__attribute__((section(".isr_vector"), used)) const vector_t g_vectors[16 + N_IRQ] = {
    (vector_t)(uintptr_t)&_estack,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0, 0, 0, 0,
    SVC_Handler,
    DebugMon_Handler,
    0,
    PendSV_Handler,
    SysTick_Handler,
    /* IRQs: all default except USART6 (71) */
    [16 + 0 ... 16 + N_IRQ - 1] = Default_Handler,
    [16 + USART6_IRQn] = USART6_IRQHandler,
};

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    SCB_CPACR |= 0xFu << 20; /* CP10, CP11 full access: FPU on */
    __asm volatile("dsb\n isb");
    bd_system_init();
    (void)main(0, 0);
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}

void HardFault_Handler(void)
{
    for (;;) { /* the independent watchdog resets the MCU; grippers keep their last PWM until then */
    }
}
