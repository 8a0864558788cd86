/* The host build of the firmware core (system C compiler, a shared library loaded by the
 * tests with ctypes): tfw.c + tproto.c + the simulated plant, driven like the Python
 * reference firmware (tensegrity_hw.firmware.Firmware): ``receive`` bytes, ``tick`` time.
 * Each tick runs one control period in the order of the board's main loop: watchdog and
 * slew (tfw_control), the PWM compare values, the plant over the period, its lengths as
 * the measurements, then STATE if due. */
#include <stdlib.h>
#include <string.h>

#include "../core/actuator.h"
#include "../core/plant_sim.h"
#include "../core/tfw.h"

#define OUT_CAP 65536

typedef struct {
    tfw_t fw;
    plant_t plant;
    uint64_t now_us;
    bool estop;
    bool broken[6];     /* fault injection: this feedback reads 0 V (a broken wire) */
    uint32_t pulse[6];
    uint8_t *out;
    size_t nout, cap;
    int overflow;
} tfwh_t;

static void emit(void *ctx, const uint8_t *frame, size_t n) {
    tfwh_t *h = ctx;
    if (h->nout + n > h->cap) {
        h->overflow = 1;
        return;
    }
    memcpy(h->out + h->nout, frame, n);
    h->nout += n;
}

static void write_pwm(tfwh_t *h) {
    for (int i = 0; i < 6; i++) {
        h->pulse[i] = act_nm_to_pulse(h->fw.setpoint_nm[i]);
    }
}

tfwh_t *tfwh_new(uint8_t major, uint8_t minor, uint8_t patch, uint8_t state_rate_hz) {
    tfwh_t *h = calloc(1, sizeof *h);
    if (!h) return NULL;
    plant_init(&h->plant, 200000000, 7400);
    tfw_config_t cfg = {{major, minor, patch}, TFW_CAP_BATTERY, state_rate_hz};
    tfw_init(&h->fw, &cfg, h->plant.pos_nm, h->plant.battery_mv, 0, emit, h);
    write_pwm(h);
    return h;
}

void tfwh_free(tfwh_t *h) { free(h); }

/* Bytes output by the last call, or (size_t)-1 if they did not fit its buffer. */
static size_t take(tfwh_t *h) {
    h->out = NULL;
    h->cap = 0;
    return h->overflow ? (size_t)-1 : h->nout;
}

static void start(tfwh_t *h, uint8_t *out, size_t cap) {
    h->out = out;
    h->cap = cap;
    h->nout = 0;
    h->overflow = 0;
}

size_t tfwh_receive(tfwh_t *h, const uint8_t *data, size_t n, uint8_t *out, size_t cap) {
    start(h, out, cap);
    tfw_receive(&h->fw, data, n, h->now_us);
    return take(h);
}

size_t tfwh_tick(tfwh_t *h, uint64_t dt_us, uint8_t *out, size_t cap) {
    start(h, out, cap);
    h->now_us += dt_us;
    tfw_control(&h->fw, h->now_us);
    write_pwm(h);
    plant_advance(&h->plant, h->pulse, (uint32_t)dt_us);
    int32_t meas[6];
    for (int i = 0; i < 6; i++) meas[i] = h->broken[i] ? 0 : h->plant.pos_nm[i];
    if (tfw_set_inputs(&h->fw, meas, h->plant.battery_mv, h->estop)) {
        write_pwm(h);
    }
    tfw_state(&h->fw);
    return take(h);
}

/* Fault injection and inputs. */
void tfwh_set_estop(tfwh_t *h, int pressed) {
    h->estop = pressed != 0;
    if (tfw_set_inputs(&h->fw, h->plant.pos_nm, h->plant.battery_mv, h->estop)) write_pwm(h);
}
void tfwh_set_battery(tfwh_t *h, uint16_t mv) {
    h->plant.battery_mv = mv;
    tfw_set_inputs(&h->fw, h->plant.pos_nm, mv, h->estop);
}
void tfwh_actuator_fault(tfwh_t *h, int i) {
    if (tfw_actuator_fault(&h->fw, i)) write_pwm(h);
}
void tfwh_break_sensor(tfwh_t *h, int i) {
    if (i >= 0 && i < 6) h->broken[i] = true;
}
void tfwh_jam(tfwh_t *h, int i, int jammed) {
    if (i >= 0 && i < 6) h->plant.jammed[i] = jammed != 0;
}

/* Observation. */
uint16_t tfwh_faults(const tfwh_t *h) { return h->fw.faults; }
uint32_t tfwh_commands(const tfwh_t *h) { return h->fw.commands; }
uint8_t tfwh_moving(const tfwh_t *h) { return tfw_moving(&h->fw); }
uint64_t tfwh_now_us(const tfwh_t *h) { return h->now_us; }
void tfwh_lengths(const tfwh_t *h, int32_t out[6]) { memcpy(out, h->fw.meas_nm, 6 * 4); }
void tfwh_targets(const tfwh_t *h, int32_t out[6]) { memcpy(out, h->fw.target_nm, 6 * 4); }
void tfwh_pulses(const tfwh_t *h, uint32_t out[6]) { memcpy(out, h->pulse, 6 * 4); }
void tfwh_decoder_counters(const tfwh_t *h, uint32_t out[3]) {
    out[0] = h->fw.dec.crc_errors;
    out[1] = h->fw.dec.discarded;
    out[2] = h->fw.dec.timeouts;
}

/* The codec alone. */
uint16_t tfwh_crc16(const uint8_t *data, size_t n) { return tproto_crc16(0xFFFFu, data, n); }
size_t tfwh_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint16_t n,
                   uint8_t *out) {
    return tproto_encode(out, type, seq, payload, n);
}
void tfwh_state_payload(uint32_t time_ms, const uint16_t lengths[6], uint8_t moving,
                        uint16_t faults, uint16_t battery_mv, uint8_t imu_valid,
                        const int16_t accel_mg[3], uint8_t out[TP_STATE_PAYLOAD]) {
    tproto_state_t s = {time_ms, {0}, moving, faults, battery_mv, imu_valid, {0}};
    memcpy(s.lengths, lengths, sizeof s.lengths);
    memcpy(s.accel_mg, accel_mg, sizeof s.accel_mg);
    tproto_state_payload(&s, out);
}
/* The firmware's verdict on one complete frame: -1 if the decoder finds no good-CRC
 * frame in it, else the NACK code its checks give (0 = acted on). */
typedef struct { int code; uint8_t type; uint16_t seq; } verdict_t;
static void on_verdict(void *ctx, const tproto_frame_t *f) {
    verdict_t *v = ctx;
    v->code = tproto_check_host_frame(f);
    v->type = f->type;
    v->seq = f->seq;
}
int tfwh_check_frame(const uint8_t *frame, size_t n, uint8_t *type, uint16_t *seq) {
    static tproto_decoder_t d;
    tproto_decoder_init(&d);
    verdict_t v = {-1, 0, 0};
    tproto_feed(&d, frame, n, 0, on_verdict, &v);
    *type = v.type;
    *seq = v.seq;
    return v.code;
}
