/* The STM32 serial protocol codec (docs/stm32_protocol.md); see tproto.h. */
#include "tproto.h"

#include <string.h>

/* CRC-16/CCITT-FALSE: table[i] = the CRC register after shifting byte i through the
 * polynomial 0x1021 (generated bit by bit; tests/test_firmware_core.py checks the C CRC
 * against the bitwise definition and the check value 0x29B1 of "123456789"). */
static const uint16_t crc_table[256] = {
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
    0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF,
    0x1231, 0x0210, 0x3273, 0x2252, 0x52B5, 0x4294, 0x72F7, 0x62D6,
    0x9339, 0x8318, 0xB37B, 0xA35A, 0xD3BD, 0xC39C, 0xF3FF, 0xE3DE,
    0x2462, 0x3443, 0x0420, 0x1401, 0x64E6, 0x74C7, 0x44A4, 0x5485,
    0xA56A, 0xB54B, 0x8528, 0x9509, 0xE5EE, 0xF5CF, 0xC5AC, 0xD58D,
    0x3653, 0x2672, 0x1611, 0x0630, 0x76D7, 0x66F6, 0x5695, 0x46B4,
    0xB75B, 0xA77A, 0x9719, 0x8738, 0xF7DF, 0xE7FE, 0xD79D, 0xC7BC,
    0x48C4, 0x58E5, 0x6886, 0x78A7, 0x0840, 0x1861, 0x2802, 0x3823,
    0xC9CC, 0xD9ED, 0xE98E, 0xF9AF, 0x8948, 0x9969, 0xA90A, 0xB92B,
    0x5AF5, 0x4AD4, 0x7AB7, 0x6A96, 0x1A71, 0x0A50, 0x3A33, 0x2A12,
    0xDBFD, 0xCBDC, 0xFBBF, 0xEB9E, 0x9B79, 0x8B58, 0xBB3B, 0xAB1A,
    0x6CA6, 0x7C87, 0x4CE4, 0x5CC5, 0x2C22, 0x3C03, 0x0C60, 0x1C41,
    0xEDAE, 0xFD8F, 0xCDEC, 0xDDCD, 0xAD2A, 0xBD0B, 0x8D68, 0x9D49,
    0x7E97, 0x6EB6, 0x5ED5, 0x4EF4, 0x3E13, 0x2E32, 0x1E51, 0x0E70,
    0xFF9F, 0xEFBE, 0xDFDD, 0xCFFC, 0xBF1B, 0xAF3A, 0x9F59, 0x8F78,
    0x9188, 0x81A9, 0xB1CA, 0xA1EB, 0xD10C, 0xC12D, 0xF14E, 0xE16F,
    0x1080, 0x00A1, 0x30C2, 0x20E3, 0x5004, 0x4025, 0x7046, 0x6067,
    0x83B9, 0x9398, 0xA3FB, 0xB3DA, 0xC33D, 0xD31C, 0xE37F, 0xF35E,
    0x02B1, 0x1290, 0x22F3, 0x32D2, 0x4235, 0x5214, 0x6277, 0x7256,
    0xB5EA, 0xA5CB, 0x95A8, 0x8589, 0xF56E, 0xE54F, 0xD52C, 0xC50D,
    0x34E2, 0x24C3, 0x14A0, 0x0481, 0x7466, 0x6447, 0x5424, 0x4405,
    0xA7DB, 0xB7FA, 0x8799, 0x97B8, 0xE75F, 0xF77E, 0xC71D, 0xD73C,
    0x26D3, 0x36F2, 0x0691, 0x16B0, 0x6657, 0x7676, 0x4615, 0x5634,
    0xD94C, 0xC96D, 0xF90E, 0xE92F, 0x99C8, 0x89E9, 0xB98A, 0xA9AB,
    0x5844, 0x4865, 0x7806, 0x6827, 0x18C0, 0x08E1, 0x3882, 0x28A3,
    0xCB7D, 0xDB5C, 0xEB3F, 0xFB1E, 0x8BF9, 0x9BD8, 0xABBB, 0xBB9A,
    0x4A75, 0x5A54, 0x6A37, 0x7A16, 0x0AF1, 0x1AD0, 0x2AB3, 0x3A92,
    0xFD2E, 0xED0F, 0xDD6C, 0xCD4D, 0xBDAA, 0xAD8B, 0x9DE8, 0x8DC9,
    0x7C26, 0x6C07, 0x5C64, 0x4C45, 0x3CA2, 0x2C83, 0x1CE0, 0x0CC1,
    0xEF1F, 0xFF3E, 0xCF5D, 0xDF7C, 0xAF9B, 0xBFBA, 0x8FD9, 0x9FF8,
    0x6E17, 0x7E36, 0x4E55, 0x5E74, 0x2E93, 0x3EB2, 0x0ED1, 0x1EF0,
};

uint16_t tproto_crc16(uint16_t crc, const uint8_t *data, size_t n) {
    for (size_t i = 0; i < n; i++) {
        crc = (uint16_t)((crc << 8) ^ crc_table[((crc >> 8) ^ data[i]) & 0xFFu]);
    }
    return crc;
}

size_t tproto_encode(uint8_t *out, uint8_t type, uint16_t seq, const uint8_t *payload,
                     uint16_t n) {
    out[0] = TPROTO_SYNC0;
    out[1] = TPROTO_SYNC1;
    out[2] = TPROTO_VERSION;
    out[3] = type;
    tproto_put_u16(out + 4, seq);
    tproto_put_u16(out + 6, n);
    if (n) {
        memcpy(out + TPROTO_HEADER, payload, n);
    }
    tproto_put_u16(out + TPROTO_HEADER + n, tproto_crc16(0xFFFFu, out + 2, (size_t)6 + n));
    return (size_t)TPROTO_HEADER + n + 2u;
}

void tproto_state_payload(const tproto_state_t *s, uint8_t out[TP_STATE_PAYLOAD]) {
    out[0] = (uint8_t)s->time_ms;
    out[1] = (uint8_t)(s->time_ms >> 8);
    out[2] = (uint8_t)(s->time_ms >> 16);
    out[3] = (uint8_t)(s->time_ms >> 24);
    for (int i = 0; i < 6; i++) {
        tproto_put_u16(out + 4 + 2 * i, s->lengths[i]);
    }
    out[16] = s->moving;
    tproto_put_u16(out + 17, s->faults);
    tproto_put_u16(out + 19, s->battery_mv);
    out[21] = s->imu_valid;
    for (int i = 0; i < 3; i++) {
        tproto_put_u16(out + 22 + 2 * i, (uint16_t)s->accel_mg[i]);
    }
}

void tproto_decoder_init(tproto_decoder_t *d) { memset(d, 0, sizeof *d); }

static void drop(tproto_decoder_t *d, uint16_t n) {
    memmove(d->buf, d->buf + n, (size_t)(d->len - n));
    d->len = (uint16_t)(d->len - n);
}

/* Drop the first sync byte and hunt again (the frame was not real). */
static void skip(tproto_decoder_t *d) {
    d->discarded++;
    drop(d, 1);
}

static unsigned scan(tproto_decoder_t *d, bool stale, tproto_on_frame on_frame, void *ctx) {
    unsigned frames = 0;
    for (;;) {
        uint16_t i = 0;
        while (i + 1u < d->len && !(d->buf[i] == TPROTO_SYNC0 && d->buf[i + 1] == TPROTO_SYNC1)) {
            i++;
        }
        if (i + 1u >= d->len) { /* no sync: keep a trailing A5 unless the buffer is stale */
            uint16_t keep = (!stale && d->len && d->buf[d->len - 1] == TPROTO_SYNC0) ? 1 : 0;
            d->discarded += (uint32_t)(d->len - keep);
            drop(d, (uint16_t)(d->len - keep));
            return frames;
        }
        if (i) {
            d->discarded += i;
            drop(d, i);
        }
        if (d->len < TPROTO_HEADER) {
            if (stale) {
                d->timeouts++;
                skip(d);
                continue;
            }
            return frames;
        }
        uint16_t length = tproto_get_u16(d->buf + 6);
        if (length > TPROTO_MAX_PAYLOAD) {
            skip(d);
            continue;
        }
        uint16_t total = (uint16_t)(TPROTO_HEADER + length + 2u);
        if (d->len < total) {
            if (stale) {
                d->timeouts++;
                skip(d);
                continue;
            }
            return frames;
        }
        uint16_t crc = tproto_get_u16(d->buf + TPROTO_HEADER + length);
        if (crc != tproto_crc16(0xFFFFu, d->buf + 2, (size_t)6 + length)) {
            d->crc_errors++;
            skip(d);
            continue;
        }
        tproto_frame_t f = {
            .version = d->buf[2],
            .type = d->buf[3],
            .seq = tproto_get_u16(d->buf + 4),
            .length = length,
            .payload = d->buf + TPROTO_HEADER,
        };
        on_frame(ctx, &f);
        frames++;
        drop(d, total);
    }
}

unsigned tproto_feed(tproto_decoder_t *d, const uint8_t *data, size_t n, uint64_t now_us,
                     tproto_on_frame on_frame, void *ctx) {
    unsigned frames = 0;
    if (d->len && d->have_rx && now_us > d->last_rx_us &&
        now_us - d->last_rx_us > TPROTO_INTER_BYTE_TIMEOUT_US) { /* clocks never run back */
        frames += scan(d, true, on_frame, ctx);
    }
    if (n && (!d->have_rx || now_us > d->last_rx_us)) {
        d->last_rx_us = now_us;
        d->have_rx = true;
    }
    while (n) {
        size_t room = sizeof d->buf - d->len;
        size_t k = n < room ? n : room;
        memcpy(d->buf + d->len, data, k);
        d->len = (uint16_t)(d->len + k);
        data += k;
        n -= k;
        frames += scan(d, false, on_frame, ctx);
    }
    return frames;
}

static unsigned popcount6(uint8_t mask) {
    unsigned n = 0;
    for (int i = 0; i < 6; i++) {
        n += (mask >> i) & 1u;
    }
    return n;
}

uint8_t tproto_check_host_frame(const tproto_frame_t *f) {
    if (f->version != TPROTO_VERSION) {
        return TP_BAD_VERSION;
    }
    switch (f->type) {
    case TP_HELLO_REQUEST:
    case TP_STOP:
    case TP_HEARTBEAT:
        return f->length == 0 ? TP_OK : TP_BAD_LENGTH;
    case TP_SET_TARGETS: {
        if (f->length == 0) {
            return TP_BAD_LENGTH;
        }
        uint8_t mask = f->payload[0];
        if (f->length != 1u + 4u * popcount6(mask)) { /* bits 6-7 do not count */
            return TP_BAD_LENGTH;
        }
        if ((mask & 0x3Fu) == 0 || (mask & 0xC0u)) {
            return TP_OUT_OF_RANGE;
        }
        return TP_OK;
    }
    default: /* unknown, or a type only the firmware sends (HELLO, STATE, ACK, NACK) */
        return TP_UNKNOWN_TYPE;
    }
}
