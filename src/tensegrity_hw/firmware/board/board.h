/* The board layer: clocks, SysTick time base, the Bluetooth UART (USART1, interrupt-driven
 * RX and TX rings), the debug UART (USART2, TX ring), six PWM outputs, the position and
 * battery ADC, the ESTOP input and the hardware watchdog. BOARD_EMU builds (QEMU
 * netduinoplus2) replace the ADC and ESTOP input by the simulated plant (core/plant_sim.c)
 * and skip the clock-tree start-up QEMU does not model. */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define BOARD_SYSCLK_HZ 168000000u
#define BOARD_CYCLES_PER_US (BOARD_SYSCLK_HZ / 1000000u)

void board_init(void);
uint64_t board_now_us(void);
/* A time stamp in core clock cycles (168 MHz, from SysTick; wraps every 25.6 s). */
uint32_t board_cycles(void);
/* Set by SysTick every millisecond; the main loop clears it. */
extern volatile uint32_t board_tick;
/* Bytes received from the host, with the cycle stamp of their arrival. */
bool board_rx_pop(uint8_t *byte, uint32_t *stamp);
bool board_rx_pending(void);
/* Queue a whole frame for the host; false (and nothing queued) if the ring is full. */
bool board_tx(const uint8_t *data, size_t n);
void board_debug(const char *text);
/* Feeds the UARTs from the TX rings (see board.c). */
void board_tx_pump(void);
void board_pwm_start(const int32_t setpoint_nm[6]);
void board_pwm_write(const int32_t setpoint_nm[6]);
void board_read_inputs(int32_t meas_nm[6], uint16_t *battery_mv, bool *estop_pressed);
void board_watchdog_kick(void);
extern volatile uint32_t board_rx_overruns, board_rx_dropped, board_tx_dropped;

#endif
