/* PIL board: QEMU's MPS2 AN386 (Cortex-M4F, 25 MHz system clock). Registers of the peripherals the PIL HAL
 * uses: two CMSDK APB UARTs and the core's SysTick. Written for this firmware (ARM DDI0479C, ARMv7-M ARM). */
#ifndef BD_PIL_BOARD_H
#define BD_PIL_BOARD_H

#include <stdint.h>

#define REG(addr) (*(volatile uint32_t *)(addr))

#define PIL_SYSCLK_HZ 25000000u
#define PIL_UART_BAUD 115200u

/* CMSDK APB UART: DATA, STATE (bit 0 TX full, bit 1 RX full), CTRL (bit 0 TX enable, bit 1 RX enable), BAUDDIV */
#define PIL_UART_LINK 0x40004000u /* UART0: the host link (HardwareInterface), QEMU -serial #1 */
#define PIL_UART_IO 0x40005000u   /* UART1: sensor/actuator packets to the Drake plant, QEMU -serial #2 */
#define UART_DATA(b) REG((b) + 0x00u)
#define UART_STATE(b) REG((b) + 0x04u)
#define UART_CTRL(b) REG((b) + 0x08u)
#define UART_INTSTATUS(b) REG((b) + 0x0Cu)
#define UART_BAUDDIV(b) REG((b) + 0x10u)
#define UART_STATE_TXFULL 0x1u
#define UART_STATE_RXFULL 0x2u
#define UART_CTRL_TX_EN 0x1u
#define UART_CTRL_RX_EN 0x2u
#define UART_CTRL_RX_INTEN 0x8u
#define UART_INT_RX 0x2u
#define PIL_UART_LINK_RX_IRQn 0 /* the AN386's interrupt lines of the UARTs' receivers */
#define PIL_UART_IO_RX_IRQn 2

#define SCB_CPACR REG(0xE000ED88u)
#define NVIC_ISER0 REG(0xE000E100u)
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)

#define PIL_STACK_PAINT 0xA5C3E1F0u /* the word the reset handler paints the stack with */

#endif
