/* Servo linear actuators on RC-servo PWM (e.g. Actuonix L16-R / PQ12-R class): a 50 Hz
 * frame whose pulse width sets the position, 1.000 ms = 156 mm (retracted) to 2.000 ms =
 * 256 mm (extended), linear in between; the position feedback potentiometer read by a
 * 12-bit ADC, 0 V .. 3.3 V over the same stroke. The mapping is shared by the board layer
 * (PWM timers at 84 MHz, see board/board.c) and the simulated plant, so the emulated
 * actuator follows exactly the pulse the firmware writes. */
#ifndef ACTUATOR_H
#define ACTUATOR_H

#include <stdint.h>

#define ACT_TIMER_HZ 84000000u                     /* TIM2/TIM5 counter clock */
#define ACT_PWM_PERIOD (ACT_TIMER_HZ / 50u)        /* 20 ms frame: 1680000 counts */
#define ACT_PULSE_MIN (ACT_TIMER_HZ / 1000u)       /* 1.000 ms: 84000 counts = 156 mm */
#define ACT_PULSE_SPAN (ACT_TIMER_HZ / 1000u)      /* +1.000 ms = +100 mm */
#define ACT_STROKE_MIN_NM 156000000
#define ACT_STROKE_NM 100000000

/* Setpoint [nm] -> compare value [timer counts], nearest count (1.19 um per count):
 * 84000 counts per 100 mm = 21 counts per 25000 nm, in 32-bit arithmetic (21 x 1e8 < 2^32). */
static inline uint32_t act_nm_to_pulse(int32_t nm) {
    int32_t x = nm - ACT_STROKE_MIN_NM;
    if (x < 0) x = 0;
    if (x > ACT_STROKE_NM) x = ACT_STROKE_NM;
    return ACT_PULSE_MIN + ((uint32_t)x * 21u + 12500u) / 25000u;
}

/* Compare value [counts] -> the position it commands [nm] (nearest nm). */
static inline int32_t act_pulse_to_nm(uint32_t pulse) {
    uint32_t c = pulse < ACT_PULSE_MIN ? 0u : pulse - ACT_PULSE_MIN;
    if (c > ACT_PULSE_SPAN) c = ACT_PULSE_SPAN;
    return ACT_STROKE_MIN_NM + (int32_t)((c * 25000u + 10u) / 21u);
}

/* 12-bit feedback reading -> length [nm] (per-actuator calibration: offset and span of
 * the ADC counts at the two ends of the stroke). */
static inline int32_t act_adc_to_nm(uint16_t adc, uint16_t adc_min, uint16_t adc_max) {
    int32_t span = (int32_t)adc_max - (int32_t)adc_min;
    if (span <= 0) return 0; /* uncalibrated: reads as a sensor failure */
    return ACT_STROKE_MIN_NM +
           (int32_t)(((int64_t)adc - adc_min) * ACT_STROKE_NM / span);
}

#endif
