/* Vector table and reset handler of the STM32F405/407 (Cortex-M4): copy .data, zero .bss,
 * run main. Unused exceptions and interrupts stop in a loop (the hardware watchdog then
 * resets the board). */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void SysTick_Handler(void);
void USART1_IRQHandler(void);
void USART2_IRQHandler(void);

void Default_Handler(void) {
    for (;;) {
    }
}

void Reset_Handler(void) {
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
    main();
    Default_Handler();
}

#define N_IRQ 82
typedef void (*vector_t)(void);

__attribute__((section(".isr_vector"), used)) const vector_t vectors[16 + N_IRQ] = {
    [0] = (vector_t)&_estack,
    [1] = Reset_Handler,
    [2 ... 14] = Default_Handler,
    [15] = SysTick_Handler,
    [16 ... 16 + 36] = Default_Handler,
    [16 + 37] = USART1_IRQHandler, /* IRQ 37 */
    [16 + 38] = USART2_IRQHandler, /* IRQ 38 */
    [16 + 39 ... 16 + N_IRQ - 1] = Default_Handler,
};
