/* Minimal register definitions for the STM32F427 (RM0090), written for this firmware: only the
 * peripherals it uses. No vendor HAL/CMSIS. */
#ifndef BD_STM32F427_H
#define BD_STM32F427_H

#include <stdint.h>

#define REG(addr) (*(volatile uint32_t *)(addr))

/* ---- core */
#define SCB_VTOR REG(0xE000ED08u)
#define SCB_CPACR REG(0xE000ED88u)
#define SCB_AIRCR REG(0xE000ED0Cu)
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER(n) REG(0xE000E100u + 4u * (n))
#define NVIC_IPR8(irq) (*(volatile uint8_t *)(0xE000E400u + (irq)))

/* ---- RCC */
#define RCC_BASE 0x40023800u
#define RCC_CR REG(RCC_BASE + 0x00u)
#define RCC_PLLCFGR REG(RCC_BASE + 0x04u)
#define RCC_CFGR REG(RCC_BASE + 0x08u)
#define RCC_AHB1ENR REG(RCC_BASE + 0x30u)
#define RCC_APB1ENR REG(RCC_BASE + 0x40u)
#define RCC_APB2ENR REG(RCC_BASE + 0x44u)
#define RCC_CSR REG(RCC_BASE + 0x74u)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
#define RCC_CSR_RMVF (1u << 24)
#define RCC_CSR_PINRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_WWDGRSTF (1u << 30)

/* ---- flash, power */
#define FLASH_ACR REG(0x40023C00u)
#define PWR_CR REG(0x40007000u)

/* ---- GPIO (port n: A = 0 ... I = 8) */
#define GPIO_BASE(n) (0x40020000u + 0x400u * (n))
#define GPIO_MODER(n) REG(GPIO_BASE(n) + 0x00u)
#define GPIO_OSPEEDR(n) REG(GPIO_BASE(n) + 0x08u)
#define GPIO_PUPDR(n) REG(GPIO_BASE(n) + 0x0Cu)
#define GPIO_BSRR(n) REG(GPIO_BASE(n) + 0x18u)
#define GPIO_AFR(n, hi) REG(GPIO_BASE(n) + 0x20u + 4u * (hi))
#define PORT_D 3u
#define PORT_F 5u
#define PORT_G 6u

/* ---- bxCAN1 */
#define CAN1_BASE 0x40006400u
#define CAN_MCR REG(CAN1_BASE + 0x000u)
#define CAN_MSR REG(CAN1_BASE + 0x004u)
#define CAN_TSR REG(CAN1_BASE + 0x008u)
#define CAN_RF0R REG(CAN1_BASE + 0x00Cu)
#define CAN_BTR REG(CAN1_BASE + 0x01Cu)
#define CAN_TIR(m) REG(CAN1_BASE + 0x180u + 0x10u * (m))
#define CAN_TDTR(m) REG(CAN1_BASE + 0x184u + 0x10u * (m))
#define CAN_TDLR(m) REG(CAN1_BASE + 0x188u + 0x10u * (m))
#define CAN_TDHR(m) REG(CAN1_BASE + 0x18Cu + 0x10u * (m))
#define CAN_RI0R REG(CAN1_BASE + 0x1B0u)
#define CAN_RDT0R REG(CAN1_BASE + 0x1B4u)
#define CAN_RDL0R REG(CAN1_BASE + 0x1B8u)
#define CAN_RDH0R REG(CAN1_BASE + 0x1BCu)
#define CAN_FMR REG(CAN1_BASE + 0x200u)
#define CAN_FM1R REG(CAN1_BASE + 0x204u)
#define CAN_FS1R REG(CAN1_BASE + 0x20Cu)
#define CAN_FFA1R REG(CAN1_BASE + 0x214u)
#define CAN_FA1R REG(CAN1_BASE + 0x21Cu)
#define CAN_FR1(b) REG(CAN1_BASE + 0x240u + 8u * (b))
#define CAN_FR2(b) REG(CAN1_BASE + 0x244u + 8u * (b))
#define CAN_MCR_INRQ (1u << 0)
#define CAN_MCR_SLEEP (1u << 1)
#define CAN_MCR_TXFP (1u << 2)
#define CAN_MCR_ABOM (1u << 6)
#define CAN_MSR_INAK (1u << 0)
#define CAN_TSR_TME0 (1u << 26)
#define CAN_TIR_TXRQ (1u << 0)
#define CAN_RF0R_FMP0 (3u << 0)
#define CAN_RF0R_RFOM0 (1u << 5)

/* ---- USART6 (APB2) */
#define USART6_BASE 0x40011400u
#define USART_SR REG(USART6_BASE + 0x00u)
#define USART_DR REG(USART6_BASE + 0x04u)
#define USART_BRR REG(USART6_BASE + 0x08u)
#define USART_CR1 REG(USART6_BASE + 0x0Cu)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)
#define USART6_IRQn 71u

/* ---- TIM4 (APB1, timer clock 84 MHz) */
#define TIM4_BASE 0x40000800u
#define TIM4_CR1 REG(TIM4_BASE + 0x00u)
#define TIM4_EGR REG(TIM4_BASE + 0x14u)
#define TIM4_CCMR1 REG(TIM4_BASE + 0x18u)
#define TIM4_CCER REG(TIM4_BASE + 0x20u)
#define TIM4_PSC REG(TIM4_BASE + 0x28u)
#define TIM4_ARR REG(TIM4_BASE + 0x2Cu)
#define TIM4_CCR1 REG(TIM4_BASE + 0x34u)
#define TIM4_CCR2 REG(TIM4_BASE + 0x38u)

/* ---- SPI5 (APB2) */
#define SPI5_BASE 0x40015000u
#define SPI5_CR1 REG(SPI5_BASE + 0x00u)
#define SPI5_SR REG(SPI5_BASE + 0x08u)
#define SPI5_DR REG(SPI5_BASE + 0x0Cu)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)

/* ---- IWDG */
#define IWDG_KR REG(0x40003000u)
#define IWDG_PR REG(0x40003004u)
#define IWDG_RLR REG(0x40003008u)

/* ---- enable bits */
#define RCC_AHB1ENR_GPIOD (1u << 3)
#define RCC_AHB1ENR_GPIOF (1u << 5)
#define RCC_AHB1ENR_GPIOG (1u << 6)
#define RCC_APB1ENR_TIM4 (1u << 2)
#define RCC_APB1ENR_CAN1 (1u << 25)
#define RCC_APB1ENR_PWR (1u << 28)
#define RCC_APB2ENR_USART6 (1u << 5)
#define RCC_APB2ENR_SPI5 (1u << 20)

#endif
