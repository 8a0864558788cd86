/* The simulated actuator plant; see plant_sim.h. */
#include "plant_sim.h"

#include "actuator.h"

void plant_init(plant_t *p, int32_t start_nm, uint16_t battery_mv) {
    for (int i = 0; i < 6; i++) {
        p->pos_nm[i] = start_nm;
        p->jammed[i] = false;
    }
    p->battery_mv = battery_mv;
}

void plant_advance(plant_t *p, const uint32_t pulse[6], uint32_t dt_us) {
    int64_t step = (int64_t)PLANT_SPEED_NM_PER_US * dt_us;
    for (int i = 0; i < 6; i++) {
        if (p->jammed[i]) {
            continue;
        }
        int64_t d = (int64_t)act_pulse_to_nm(pulse[i]) - p->pos_nm[i];
        if (d > step) d = step;
        if (d < -step) d = -step;
        p->pos_nm[i] += (int32_t)d;
    }
}
