/* The firmware logic of the robot's STM32 board (docs/stm32_protocol.md, docs/firmware.md):
 * HELLO, SET_TARGETS / STOP with ACK/NACK and duplicate detection, HEARTBEAT, the host
 * watchdog, FAULT handling (ESTOP input, stall / over-current, sensor range, low battery),
 * actuator limits and slew, STATE at a fixed rate. Portable C11: no I/O, no clock, no
 * allocation. The board layer (or the host test library) feeds it bytes, time and
 * measurements and writes its setpoints to the PWM outputs.
 *
 * Units: lengths in nanometres (int32: 156 mm = 156000000), speeds in wire units of
 * 0.1 mm/s, time in microseconds since boot (uint64), battery in mV. */
#ifndef TFW_H
#define TFW_H

#include "tproto.h"

#define TFW_N 6
#define TFW_NM_PER_WIRE 100000          /* 0.1 mm */
#define TFW_MIN_LEN_WIRE 1560u          /* 156.0 mm */
#define TFW_MAX_LEN_WIRE 2560u          /* 256.0 mm */
#define TFW_MIN_LEN_NM 156000000
#define TFW_MAX_LEN_NM 256000000
#define TFW_REST_NM 200000000        /* mid-stroke: the home length */
#define TFW_MAX_SPEED_WIRE 140u         /* 14.0 mm/s */
#define TFW_SENSOR_MIN_NM 150000000     /* plausible measurements: the stroke +- 6 mm */
#define TFW_SENSOR_MAX_NM 262000000
#define TFW_WATCHDOG_US 500000u         /* host silence that stops the actuators */
#define TFW_MOVING_NM 50000             /* STATE moving bit: 0.05 mm from the target */
#define TFW_STALL_ERR_NM 2000000        /* a setpoint-to-measurement error of 2 mm ... */
#define TFW_STALL_US 250000u            /* ... held for 250 ms is a stall */
#define TFW_LOW_BATTERY_MV 6600u        /* 2S LiPo under load; clears above ... */
#define TFW_BATTERY_OK_MV 6800u

enum tfw_fault {
    TFW_FAULT_ACTUATORS = 0x003F, /* bits 0-5: A1..A6 stalled / over-current / sensor */
    TFW_FAULT_WATCHDOG = 1u << 8,
    TFW_FAULT_LOW_BATTERY = 1u << 9,
    TFW_FAULT_ESTOP = 1u << 10,
};

enum tfw_capability { TFW_CAP_IMU = 1, TFW_CAP_FORCE = 2, TFW_CAP_BATTERY = 4 };

/* Events returned to the board: the setpoints changed now (a command was applied or the
 * actuators were stopped): write the PWM outputs without waiting for the next tick. */
#define TFW_EV_SETPOINTS 1u

typedef void (*tfw_emit)(void *ctx, const uint8_t *frame, size_t n);

typedef struct {
    uint8_t version[3];     /* firmware major, minor, patch (HELLO) */
    uint16_t capabilities;  /* HELLO capability bits */
    uint8_t state_rate_hz;  /* STATE rate (>= 20) */
} tfw_config_t;

typedef struct {
    tfw_config_t cfg;
    tproto_decoder_t dec;
    tfw_emit emit;
    void *ctx;
    uint64_t now_us;        /* time of the last tfw_control */
    uint64_t last_host_us;  /* last accepted host frame (UINT64_MAX: none yet, unarmed) */
    uint64_t next_state_us;
    int32_t meas_nm[TFW_N];     /* measured lengths (ADC or plant) */
    int32_t target_nm[TFW_N];   /* commanded end points */
    int32_t setpoint_nm[TFW_N]; /* the slewing setpoint sent to the PWM outputs */
    uint16_t speed[TFW_N];      /* commanded speed, wire units */
    uint32_t slew_rem[TFW_N];   /* sub-nanometre remainder of the slew */
    uint32_t stall_us[TFW_N];   /* how long the tracking error has exceeded the limit */
    uint64_t inputs_us;         /* control time of the last tfw_set_inputs */
    uint16_t faults;
    uint16_t battery_mv;
    bool estop;
    uint16_t tx_seq;
    bool have_last[2];          /* [0] SET_TARGETS, [1] STOP: last seq and its answer */
    uint16_t last_seq[2];
    uint8_t last_code[2];
    uint32_t events;            /* accumulated by the frame handler */
    uint32_t commands;          /* SET_TARGETS applied (retries not counted) */
    uint32_t nacks;
    uint32_t frames_in;
} tfw_t;

/* Boot: every actuator holds where it is measured; nothing moves until SET_TARGETS. */
void tfw_init(tfw_t *fw, const tfw_config_t *cfg, const int32_t meas_nm[TFW_N],
              uint16_t battery_mv, uint64_t now_us, tfw_emit emit, void *ctx);

/* Bytes from the host that arrived at ``now_us``; replies go to ``emit``. Returns events. */
uint32_t tfw_receive(tfw_t *fw, const uint8_t *data, size_t n, uint64_t now_us);

/* The measurements at the end of a control period, and the ESTOP input: sensor range,
 * stall (the period's setpoint missed by more than 2 mm for more than 250 ms), battery,
 * ESTOP. Returns events. */
uint32_t tfw_set_inputs(tfw_t *fw, const int32_t meas_nm[TFW_N], uint16_t battery_mv,
                        bool estop_pressed);

/* The board detected over-current on actuator i (0..5): it is stopped, its fault bit set
 * until an ACKed STOP. Returns events. */
uint32_t tfw_actuator_fault(tfw_t *fw, int i);

/* Time passes to ``now_us``: the host watchdog, the slew of the setpoints towards the
 * targets at the commanded speeds. Returns events. */
uint32_t tfw_control(tfw_t *fw, uint64_t now_us);

/* Sends STATE if one is due at the time of the last tfw_control. Returns true if sent. */
bool tfw_state(tfw_t *fw);

/* The moving mask of STATE: actuators more than 0.05 mm from their targets. */
uint8_t tfw_moving(const tfw_t *fw);

#endif
