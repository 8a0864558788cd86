/* The few STM32F405/407 registers this firmware uses (RM0090), written for it: RCC, FLASH,
 * GPIO, USART, TIM2/TIM5, ADC1, IWDG, and the Cortex-M4 SysTick, NVIC and SCB. */
#ifndef STM32F4_H
#define STM32F4_H

#include <stdint.h>

#define REG(addr) (*(volatile uint32_t *)(addr))

/* RCC */
#define RCC_BASE 0x40023800u
#define RCC_CR REG(RCC_BASE + 0x00)
#define RCC_PLLCFGR REG(RCC_BASE + 0x04)
#define RCC_CFGR REG(RCC_BASE + 0x08)
#define RCC_AHB1ENR REG(RCC_BASE + 0x30)
#define RCC_APB1ENR REG(RCC_BASE + 0x40)
#define RCC_APB2ENR REG(RCC_BASE + 0x44)
#define RCC_CSR REG(RCC_BASE + 0x74)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_CSR_LSION (1u << 0)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_RMVF (1u << 24)

/* FLASH interface */
#define FLASH_ACR REG(0x40023C00u)

/* GPIO */
#define GPIOA_BASE 0x40020000u
#define GPIOB_BASE 0x40020400u
#define GPIOC_BASE 0x40020800u
#define GPIO_MODER(b) REG((b) + 0x00)
#define GPIO_OSPEEDR(b) REG((b) + 0x08)
#define GPIO_PUPDR(b) REG((b) + 0x0C)
#define GPIO_IDR(b) REG((b) + 0x10)
#define GPIO_AFR(b, n) REG((b) + 0x20 + 4u * (n))

/* USART (F4 "USARTv1": SR/DR) */
#define USART1_BASE 0x40011000u
#define USART2_BASE 0x40004400u
#define USART_SR(b) REG((b) + 0x00)
#define USART_DR(b) REG((b) + 0x04)
#define USART_BRR(b) REG((b) + 0x08)
#define USART_CR1(b) REG((b) + 0x0C)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)

/* General-purpose timers TIM2 and TIM5 (32-bit) */
#define TIM2_BASE 0x40000000u
#define TIM5_BASE 0x40000C00u
#define TIM_CR1(b) REG((b) + 0x00)
#define TIM_EGR(b) REG((b) + 0x14)
#define TIM_CCMR1(b) REG((b) + 0x18)
#define TIM_CCMR2(b) REG((b) + 0x1C)
#define TIM_CCER(b) REG((b) + 0x20)
#define TIM_PSC(b) REG((b) + 0x28)
#define TIM_ARR(b) REG((b) + 0x2C)
#define TIM_CCR(b, ch) REG((b) + 0x34 + 4u * ((ch) - 1u))

/* ADC1 */
#define ADC1_BASE 0x40012000u
#define ADC_SR REG(ADC1_BASE + 0x00)
#define ADC_CR2 REG(ADC1_BASE + 0x08)
#define ADC_SMPR1 REG(ADC1_BASE + 0x0C)
#define ADC_SMPR2 REG(ADC1_BASE + 0x10)
#define ADC_SQR1 REG(ADC1_BASE + 0x2C)
#define ADC_SQR3 REG(ADC1_BASE + 0x34)
#define ADC_DR REG(ADC1_BASE + 0x4C)
#define ADC_CCR REG(0x40012304u)

/* Independent watchdog */
#define IWDG_KR REG(0x40003000u)
#define IWDG_PR REG(0x40003004u)
#define IWDG_RLR REG(0x40003008u)

/* Cortex-M4 core */
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER(n) REG(0xE000E100u + 4u * (n))
#define NVIC_IPR8(n) (*(volatile uint8_t *)(0xE000E400u + (n)))
#define SCB_ICSR REG(0xE000ED04u)
#define SCB_SHPR3 REG(0xE000ED20u)
#define SCB_ICSR_PENDSTSET (1u << 26)

#define IRQ_USART1 37
#define IRQ_USART2 38

static inline void irq_enable(int n) { NVIC_ISER(n / 32) = 1u << (n % 32); }
static inline void irq_priority(int n, uint8_t prio) { NVIC_IPR8(n) = (uint8_t)(prio << 4); }
static inline void cpu_wfi(void) { __asm volatile("wfi"); }
static inline void cpu_irq_off(void) { __asm volatile("cpsid i" ::: "memory"); }
static inline void cpu_irq_on(void) { __asm volatile("cpsie i" ::: "memory"); }

#endif
