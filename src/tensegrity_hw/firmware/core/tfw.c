/* The firmware logic; see tfw.h and docs/stm32_protocol.md (the rules cited below). */
#include "tfw.h"

#include <string.h>

static void send(tfw_t *fw, uint8_t type, const uint8_t *payload, uint16_t n) {
    uint8_t frame[TPROTO_HEADER + 32 + 2];
    size_t len = tproto_encode(frame, type, fw->tx_seq, payload, n);
    fw->tx_seq = (uint16_t)(fw->tx_seq + 1u); /* +1 per frame of any type, wraps */
    fw->emit(fw->ctx, frame, len);
}

static void send_answer(tfw_t *fw, uint16_t seq, uint8_t type, uint8_t code) {
    uint8_t p[4] = {(uint8_t)seq, (uint8_t)(seq >> 8), type, code};
    if (code) {
        fw->nacks++;
        send(fw, TP_NACK, p, 4);
    } else {
        send(fw, TP_ACK, p, 3);
    }
}

static int32_t clamp_len(int32_t nm) {
    return nm < TFW_MIN_LEN_NM ? TFW_MIN_LEN_NM : nm > TFW_MAX_LEN_NM ? TFW_MAX_LEN_NM : nm;
}

static bool plausible(int32_t nm) { return nm >= TFW_SENSOR_MIN_NM && nm <= TFW_SENSOR_MAX_NM; }

/* Actuator i holds where it is measured (STOP, watchdog, ESTOP, faults) -- or, when its
 * reading is implausible (a sensor failure), where it was last commanded: a broken wire
 * never drives an actuator to an end of its stroke. */
static void hold(tfw_t *fw, int i) {
    int32_t at = plausible(fw->meas_nm[i]) ? fw->meas_nm[i] : fw->setpoint_nm[i];
    fw->target_nm[i] = fw->setpoint_nm[i] = clamp_len(at);
    fw->slew_rem[i] = 0;
    fw->stall_us[i] = 0;
}

static void hold_all(tfw_t *fw) {
    for (int i = 0; i < TFW_N; i++) {
        hold(fw, i);
    }
    fw->events |= TFW_EV_SETPOINTS;
}

void tfw_init(tfw_t *fw, const tfw_config_t *cfg, const int32_t meas_nm[TFW_N],
              uint16_t battery_mv, uint64_t now_us, tfw_emit emit, void *ctx) {
    memset(fw, 0, sizeof *fw);
    fw->cfg = *cfg;
    tproto_decoder_init(&fw->dec);
    fw->emit = emit;
    fw->ctx = ctx;
    fw->now_us = fw->next_state_us = fw->inputs_us = now_us;
    fw->last_host_us = UINT64_MAX; /* the watchdog is armed by the first accepted host frame */
    memcpy(fw->meas_nm, meas_nm, sizeof fw->meas_nm);
    fw->battery_mv = battery_mv;
    for (int i = 0; i < TFW_N; i++) {
        fw->speed[i] = TFW_MAX_SPEED_WIRE;
        fw->setpoint_nm[i] = TFW_REST_NM; /* where a boot reading that is off the stroke holds */
        hold(fw, i);
    }
}

/* SET_TARGETS that passed the frame checks: values, then faults (NACK precedence). */
static uint8_t apply_targets(tfw_t *fw, const uint8_t *p) {
    uint8_t mask = p[0];
    const uint8_t *t = p + 1;
    for (int i = 0; i < TFW_N; i++) {
        if (!(mask >> i & 1u)) {
            continue;
        }
        uint16_t len = tproto_get_u16(t), speed = tproto_get_u16(t + 2);
        if (len < TFW_MIN_LEN_WIRE || len > TFW_MAX_LEN_WIRE || speed < 1u ||
            speed > TFW_MAX_SPEED_WIRE) {
            return TP_OUT_OF_RANGE;
        }
        t += 4;
    }
    if ((fw->faults & TFW_FAULT_ESTOP) || (fw->faults & mask)) {
        return TP_FAULT_ACTIVE;
    }
    t = p + 1;
    for (int i = 0; i < TFW_N; i++) {
        if (!(mask >> i & 1u)) {
            continue;
        }
        fw->target_nm[i] = (int32_t)tproto_get_u16(t) * TFW_NM_PER_WIRE;
        fw->speed[i] = tproto_get_u16(t + 2);
        fw->slew_rem[i] = 0;
        fw->stall_us[i] = 0;
        t += 4;
    }
    fw->commands++;
    fw->events |= TFW_EV_SETPOINTS;
    return TP_OK;
}

static uint8_t apply_stop(tfw_t *fw) {
    fw->faults &= (uint16_t)~TFW_FAULT_ACTUATORS; /* the host acknowledges stall faults */
    hold_all(fw);
    return TP_OK;
}

typedef struct {
    tfw_t *fw;
    uint64_t now_us;
} rx_ctx_t;

static void on_frame(void *vctx, const tproto_frame_t *f) {
    rx_ctx_t *rx = vctx;
    tfw_t *fw = rx->fw;
    bool accepted = false;
    fw->frames_in++;
    uint8_t code = tproto_check_host_frame(f);
    if (code) { /* a NACKed frame does not feed the watchdog */
        send_answer(fw, f->seq, f->type, code);
        return;
    }
    switch (f->type) {
    case TP_HELLO_REQUEST: {
        fw->have_last[0] = fw->have_last[1] = false; /* a new host session */
        uint8_t p[TP_HELLO_PAYLOAD] = {
            fw->cfg.version[0], fw->cfg.version[1], fw->cfg.version[2],
            (uint8_t)fw->cfg.capabilities, (uint8_t)(fw->cfg.capabilities >> 8),
            TFW_N, fw->cfg.state_rate_hz};
        send(fw, TP_HELLO, p, sizeof p);
        accepted = true;
        break;
    }
    case TP_HEARTBEAT:
        accepted = true;
        break;
    case TP_SET_TARGETS:
    case TP_STOP: {
        int k = f->type == TP_STOP;
        if (fw->have_last[k] && fw->last_seq[k] == f->seq) {
            code = fw->last_code[k]; /* a retry: answered as before, not applied again */
        } else {
            code = k ? apply_stop(fw) : apply_targets(fw, f->payload);
            if (code == TP_OK) { /* a new command: the watchdog's hold is over */
                fw->faults &= (uint16_t)~TFW_FAULT_WATCHDOG;
            }
            fw->have_last[k] = true;
            fw->last_seq[k] = f->seq;
            fw->last_code[k] = code;
        }
        send_answer(fw, f->seq, f->type, code);
        accepted = code == TP_OK;
        break;
    }
    default: /* not reached: tproto_check_host_frame refused it */
        break;
    }
    if (accepted) { /* feeds the watchdog; WATCHDOG stays set while its hold lasts */
        fw->last_host_us = rx->now_us;
    }
}

uint32_t tfw_receive(tfw_t *fw, const uint8_t *data, size_t n, uint64_t now_us) {
    rx_ctx_t rx = {fw, now_us};
    fw->events = 0;
    tproto_feed(&fw->dec, data, n, now_us, on_frame, &rx);
    return fw->events;
}

uint32_t tfw_set_inputs(tfw_t *fw, const int32_t meas_nm[TFW_N], uint16_t battery_mv,
                        bool estop_pressed) {
    fw->events = 0;
    memcpy(fw->meas_nm, meas_nm, sizeof fw->meas_nm);
    for (int i = 0; i < TFW_N; i++) { /* a reading off the stroke is a sensor failure */
        if (!plausible(meas_nm[i]) && !(fw->faults >> i & 1u)) {
            fw->faults |= (uint16_t)(1u << i);
            hold(fw, i);
            fw->events |= TFW_EV_SETPOINTS;
        }
    }
    uint64_t since = fw->now_us - fw->inputs_us; /* control time since the last inputs */
    fw->inputs_us = fw->now_us;
    uint32_t elapsed = since > TFW_STALL_US ? TFW_STALL_US + 1u : (uint32_t)since;
    for (int i = 0; i < TFW_N; i++) { /* the period's setpoint not reached: a stall? */
        int32_t err = fw->setpoint_nm[i] - meas_nm[i];
        if (!plausible(meas_nm[i]) || (err < 0 ? -err : err) <= TFW_STALL_ERR_NM) {
            fw->stall_us[i] = 0;
        } else if ((fw->stall_us[i] += elapsed) > TFW_STALL_US) {
            fw->faults |= (uint16_t)(1u << i); /* stopped until an ACKed STOP */
            hold(fw, i);
            fw->events |= TFW_EV_SETPOINTS;
        }
    }
    fw->battery_mv = battery_mv;
    if (battery_mv < TFW_LOW_BATTERY_MV) {
        fw->faults |= TFW_FAULT_LOW_BATTERY;
    } else if (battery_mv > TFW_BATTERY_OK_MV) {
        fw->faults &= (uint16_t)~TFW_FAULT_LOW_BATTERY;
    }
    if (estop_pressed && !fw->estop) {
        fw->faults |= TFW_FAULT_ESTOP;
        hold_all(fw);
    } else if (!estop_pressed && fw->estop) {
        fw->faults &= (uint16_t)~TFW_FAULT_ESTOP; /* actuators stay stopped */
    }
    fw->estop = estop_pressed;
    return fw->events;
}

uint32_t tfw_actuator_fault(tfw_t *fw, int i) {
    fw->events = 0;
    if (i >= 0 && i < TFW_N) {
        fw->faults |= (uint16_t)(1u << i);
        hold(fw, i);
        fw->events |= TFW_EV_SETPOINTS;
    }
    return fw->events;
}

uint32_t tfw_control(tfw_t *fw, uint64_t now_us) {
    fw->events = 0;
    uint64_t dt = now_us > fw->now_us ? now_us - fw->now_us : 0;
    fw->now_us = now_us;
    if (now_us > fw->last_host_us && now_us - fw->last_host_us > TFW_WATCHDOG_US &&
        !(fw->faults & TFW_FAULT_WATCHDOG)) {
        fw->faults |= TFW_FAULT_WATCHDOG; /* held, and the bit set, until a new command */
        hold_all(fw);
    }
    if (dt > 10000000u) {
        dt = 10000000u; /* slew of at most 10 s per call: no overflow below */
    }
    for (int i = 0; i < TFW_N; i++) {
        int32_t d = fw->target_nm[i] - fw->setpoint_nm[i];
        if (d) { /* speed [0.1 mm/s] * dt [us] / 10 = nm; 140 x 1e7 fits 32 bits */
            uint32_t acc = (uint32_t)fw->speed[i] * (uint32_t)dt + fw->slew_rem[i];
            uint32_t step = acc / 10u;
            fw->slew_rem[i] = acc % 10u;
            int32_t mag = d < 0 ? -d : d;
            if (step >= (uint32_t)mag) {
                fw->setpoint_nm[i] = fw->target_nm[i];
                fw->slew_rem[i] = 0;
            } else {
                fw->setpoint_nm[i] += d < 0 ? -(int32_t)step : (int32_t)step;
            }
        }
        fw->setpoint_nm[i] = clamp_len(fw->setpoint_nm[i]);
    }
    return fw->events;
}

uint8_t tfw_moving(const tfw_t *fw) {
    uint8_t m = 0;
    for (int i = 0; i < TFW_N; i++) {
        int32_t d = fw->target_nm[i] - fw->meas_nm[i];
        if ((d < 0 ? -d : d) > TFW_MOVING_NM) {
            m |= (uint8_t)(1u << i);
        }
    }
    return m;
}

static uint16_t to_wire(int32_t nm) { /* nearest 0.1 mm, never 0 or 65535 */
    if (nm < TFW_NM_PER_WIRE / 2) return 1;
    int32_t w = (nm - TFW_NM_PER_WIRE / 2) / TFW_NM_PER_WIRE + 1; /* no overflow near 2^31 */
    return (uint16_t)(w > 65534 ? 65534 : w);
}

bool tfw_state(tfw_t *fw) {
    if (fw->now_us < fw->next_state_us) {
        return false;
    }
    /* the HELLO's rate on average: due one period after this one was due (not after
     * now), unless a long control period left it behind */
    uint32_t period = 1000000u / fw->cfg.state_rate_hz;
    fw->next_state_us += period;
    if (fw->next_state_us <= fw->now_us) {
        fw->next_state_us = fw->now_us + period;
    }
    tproto_state_t s = {
        .time_ms = (uint32_t)(fw->now_us / 1000u),
        .moving = tfw_moving(fw),
        .faults = fw->faults,
        .battery_mv = fw->battery_mv,
        .imu_valid = 0,
    };
    for (int i = 0; i < TFW_N; i++) {
        s.lengths[i] = to_wire(fw->meas_nm[i]);
    }
    uint8_t p[TP_STATE_PAYLOAD];
    tproto_state_payload(&s, p);
    send(fw, TP_STATE, p, sizeof p);
    return true;
}
