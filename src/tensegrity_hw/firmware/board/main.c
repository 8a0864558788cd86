/* The firmware's main loop: the board layer around the portable core (core/tfw.c).
 *
 * Every received byte goes to the core with its arrival time; a command that changes the
 * setpoints is written to the PWM outputs at once (not at the next tick), and the time from
 * the RX interrupt of the frame's last byte to the end of the PWM compare writes is
 * measured in core clock cycles (SysTick at 168 MHz; under QEMU -icount it counts virtual
 * time, see docs/firmware.md). Every millisecond: inputs, watchdog and slew, PWM, STATE when
 * due. Once a second a status line on the debug UART. Idle: WFI. */
#include "../core/tfw.h"
#include "board.h"
#include "stm32f4.h"

/* 1.1.0: WATCHDOG stays set while its hold lasts; the watchdog is armed by the first host
 * frame (docs/stm32_protocol.md, Timing) */
#define FW_MAJOR 1
#define FW_MINOR 1
#define FW_PATCH 0
#define FW_STR_(x) #x
#define FW_STR(x) FW_STR_(x)
#define FW_VERSION FW_STR(FW_MAJOR) "." FW_STR(FW_MINOR) "." FW_STR(FW_PATCH)

static tfw_t fw;
static uint32_t lat_max, lat_last, lat_n, lat_min = UINT32_MAX, tick_max;

static void emit(void *ctx, const uint8_t *frame, size_t n) {
    (void)ctx;
    board_tx(frame, n);
}

static char *put_u32(char *p, uint32_t v) {
    char tmp[10];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) *p++ = tmp[--n];
    return p;
}

static char *put_str(char *p, const char *s) {
    while (*s) *p++ = *s++;
    return p;
}

static void report(uint64_t now_us) {
    char line[320], *p = line; /* 14 labels (~175 chars) + 14 values of <= 10 digits */
    p = put_str(p, "fw t_ms=");
    p = put_u32(p, (uint32_t)(now_us / 1000u));
    p = put_str(p, " frames=");
    p = put_u32(p, fw.frames_in);
    p = put_str(p, " commands=");
    p = put_u32(p, fw.commands);
    p = put_str(p, " nacks=");
    p = put_u32(p, fw.nacks);
    p = put_str(p, " crc_errors=");
    p = put_u32(p, fw.dec.crc_errors);
    p = put_str(p, " timeouts=");
    p = put_u32(p, fw.dec.timeouts);
    p = put_str(p, " faults=");
    p = put_u32(p, fw.faults);
    p = put_str(p, " rx2pwm_n=");
    p = put_u32(p, lat_n);
    p = put_str(p, " rx2pwm_last_cycles=");
    p = put_u32(p, lat_last);
    p = put_str(p, " rx2pwm_min_cycles=");
    p = put_u32(p, lat_n ? lat_min : 0);
    p = put_str(p, " rx2pwm_max_cycles=");
    p = put_u32(p, lat_max);
    p = put_str(p, " tick_max_cycles=");
    p = put_u32(p, tick_max);
    p = put_str(p, " rx_overruns=");
    p = put_u32(p, board_rx_overruns);
    p = put_str(p, " tx_dropped=");
    p = put_u32(p, board_tx_dropped);
    p = put_str(p, "\n");
    *p = 0;
    board_debug(line);
}

int main(void) {
    board_init();
    int32_t meas[6];
    uint16_t battery;
    bool estop;
    board_read_inputs(meas, &battery, &estop);
    tfw_config_t cfg = {{FW_MAJOR, FW_MINOR, FW_PATCH}, TFW_CAP_BATTERY, 50};
    tfw_init(&fw, &cfg, meas, battery, board_now_us(), emit, 0);
    board_pwm_start(fw.setpoint_nm);
#ifdef BOARD_EMU
    board_debug("tensegrity firmware " FW_VERSION " (emulated plant) up\n");
#else
    board_debug("tensegrity firmware " FW_VERSION " up\n");
#endif
    uint64_t next_report = board_now_us() + 1000000u, last_arrival = 0;
    for (;;) {
        board_watchdog_kick();
        uint8_t b[64];
        uint32_t stamp[64];
        unsigned n = 0;
        while (n < 64 && board_rx_pop(&b[n], &stamp[n])) n++;
        if (n) { /* arrival times [us] from the cycle stamps, never backwards */
            uint32_t now_cyc = board_cycles();
            uint64_t now = board_now_us();
            for (unsigned i = 0; i < n; i++) {
                uint64_t arrival = now - (now_cyc - stamp[i]) / BOARD_CYCLES_PER_US;
                if (arrival < last_arrival) arrival = last_arrival;
                last_arrival = arrival;
                if (tfw_receive(&fw, &b[i], 1, arrival) & TFW_EV_SETPOINTS) {
                    tfw_control(&fw, board_now_us());
                    board_pwm_write(fw.setpoint_nm);
                    lat_last = board_cycles() - stamp[i];
                    lat_n++;
                    if (lat_last > lat_max) lat_max = lat_last;
                    if (lat_last < lat_min) lat_min = lat_last;
                }
            }
        }
        if (board_tick) { /* one control period; its duration bounds a command's wait */
            uint32_t c0 = board_cycles();
            board_tick = 0;
            board_read_inputs(meas, &battery, &estop);
            tfw_set_inputs(&fw, meas, battery, estop);
            uint64_t now = board_now_us();
            tfw_control(&fw, now);
            board_pwm_write(fw.setpoint_nm);
            tfw_state(&fw);
            if (now >= next_report) {
                next_report += 1000000u;
                report(now);
            }
            uint32_t d = board_cycles() - c0;
            if (d > tick_max) tick_max = d;
        }
        board_tx_pump();
        cpu_irq_off();
        if (!board_tick && !board_rx_pending()) cpu_wfi(); /* an interrupt still wakes it */
        cpu_irq_on();
    }
}
