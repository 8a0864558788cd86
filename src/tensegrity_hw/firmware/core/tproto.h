/* The STM32 serial protocol, version 1 (docs/stm32_protocol.md): CRC, frame encoder and
 * the firmware-side streaming decoder. Portable C11, no allocation, no I/O.
 *
 * Frame: A5 5A | version u8 | type u8 | seq u16 | length u16 | payload | crc u16, all
 * little-endian; CRC-16/CCITT-FALSE over version .. end of payload. */
#ifndef TPROTO_H
#define TPROTO_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define TPROTO_VERSION 1u
#define TPROTO_SYNC0 0xA5u
#define TPROTO_SYNC1 0x5Au
#define TPROTO_HEADER 8u          /* sync, version, type, seq, length */
#define TPROTO_MAX_PAYLOAD 256u
#define TPROTO_MAX_FRAME (TPROTO_HEADER + TPROTO_MAX_PAYLOAD + 2u)
#define TPROTO_INTER_BYTE_TIMEOUT_US 50000u /* a partial frame is abandoned after this silence */

enum tproto_type {
    TP_HELLO_REQUEST = 0x01,
    TP_HELLO = 0x02,
    TP_SET_TARGETS = 0x10,
    TP_STOP = 0x11,
    TP_HEARTBEAT = 0x12,
    TP_STATE = 0x20,
    TP_ACK = 0x30,
    TP_NACK = 0x31,
};

enum tproto_nack {
    TP_OK = 0,
    TP_UNKNOWN_TYPE = 1,
    TP_BAD_LENGTH = 2,
    TP_OUT_OF_RANGE = 3,
    TP_FAULT_ACTIVE = 4,
    TP_BAD_VERSION = 5,
};

#define TP_STATE_PAYLOAD 28u
#define TP_HELLO_PAYLOAD 7u

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0), table driven;
 * ``crc`` is the running value (start with 0xFFFF). */
uint16_t tproto_crc16(uint16_t crc, const uint8_t *data, size_t n);

/* Writes a complete frame into ``out`` (room for TPROTO_HEADER + n + 2 bytes); returns its
 * length. */
size_t tproto_encode(uint8_t *out, uint8_t type, uint16_t seq, const uint8_t *payload,
                     uint16_t n);

/* The STATE payload (28 bytes). lengths in 0.1 mm, battery in mV, accel in mg. */
typedef struct {
    uint32_t time_ms;
    uint16_t lengths[6];
    uint8_t moving;
    uint16_t faults;
    uint16_t battery_mv;
    uint8_t imu_valid;
    int16_t accel_mg[3];
} tproto_state_t;

void tproto_state_payload(const tproto_state_t *s, uint8_t out[TP_STATE_PAYLOAD]);

/* A frame the decoder found: good CRC. ``payload`` points into the decoder's buffer and is
 * valid until the next call that feeds it. */
typedef struct {
    uint8_t version;
    uint8_t type;
    uint16_t seq;
    uint16_t length;
    const uint8_t *payload;
} tproto_frame_t;

/* Incremental decoder (the algorithm of tensegrity_hw.protocol.Decoder): scans for A5 5A;
 * a length above 256 or a CRC mismatch drops the first sync byte and scans again; a partial
 * frame followed by more than 50 ms of silence is abandoned the same way, before the bytes
 * that end the silence are looked at. */
typedef struct {
    uint8_t buf[TPROTO_MAX_FRAME];
    uint16_t len;
    bool have_rx;
    uint64_t last_rx_us;
    uint32_t crc_errors, discarded, timeouts;
} tproto_decoder_t;

typedef void (*tproto_on_frame)(void *ctx, const tproto_frame_t *f);

void tproto_decoder_init(tproto_decoder_t *d);

/* Feeds ``n`` bytes that arrived at ``now_us``; calls ``on_frame`` for every good-CRC frame.
 * Returns the number of frames delivered. */
unsigned tproto_feed(tproto_decoder_t *d, const uint8_t *data, size_t n, uint64_t now_us,
                     tproto_on_frame on_frame, void *ctx);

/* The firmware's check of a good-CRC host frame, in the documented NACK precedence:
 * BAD_VERSION, UNKNOWN_TYPE (incl. firmware-only types), BAD_LENGTH, OUT_OF_RANGE of the
 * SET_TARGETS mask. Returns TP_OK for a frame the firmware acts on. Values (lengths,
 * speeds) and faults are checked by the firmware logic (tfw.c). */
uint8_t tproto_check_host_frame(const tproto_frame_t *f);

static inline uint16_t tproto_get_u16(const uint8_t *p) {
    return (uint16_t)(p[0] | (uint16_t)p[1] << 8);
}
static inline void tproto_put_u16(uint8_t *p, uint16_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

#endif
