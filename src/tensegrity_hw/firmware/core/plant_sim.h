/* The simulated actuator plant of the emulator builds (QEMU image, host test library): each
 * actuator moves towards the position its PWM pulse commands, at most at the servo's own
 * top speed, unless jammed (fault injection: it does not move, as a stalled actuator). Its
 * lengths stand in for the ADC feedback. The firmware slews the pulse at the commanded
 * speed (<= 14 mm/s, docs/stm32_protocol.md), so the actuator moves at the documented
 * slew; its top speed, 15 mm/s, is just above that limit so that it follows the pulse
 * without lagging by the 1.19 um timer quantisation. */
#ifndef PLANT_SIM_H
#define PLANT_SIM_H

#include <stdbool.h>
#include <stdint.h>

#define PLANT_SPEED_NM_PER_US 15 /* 15 mm/s */

typedef struct {
    int32_t pos_nm[6];
    bool jammed[6];
    uint16_t battery_mv;
} plant_t;

void plant_init(plant_t *p, int32_t start_nm, uint16_t battery_mv);

/* ``dt_us`` passes with the outputs at ``pulse`` (timer compare values). */
void plant_advance(plant_t *p, const uint32_t pulse[6], uint32_t dt_us);

#endif
