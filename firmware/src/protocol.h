/* Framing, CRC and message codec of docs/PROTOCOL.md in plain C (C99).
 *
 * No Arduino, no dynamic memory, no globals: compiled into the firmware and, unchanged, into
 * native host test programs (firmware/test/).
 */
#ifndef MOBIPULATOR_PROTOCOL_H
#define MOBIPULATOR_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#include "protocol_constants.h"

#ifdef __cplusplus
extern "C" {
#endif

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR). */
uint16_t mp_crc16(const uint8_t *data, size_t len);

/* COBS-encode len bytes into out (room for len + 1 + len / 254); returns the encoded length. */
size_t mp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);

/* Decode a COBS block in place; *out_len gets the decoded length. Returns 0 or MP_ERR_BAD_COBS. */
uint8_t mp_cobs_decode_inplace(uint8_t *buf, size_t len, size_t *out_len);

typedef struct {
  uint8_t type;
  uint8_t tag;
  uint8_t payload_len;
  const uint8_t *payload; /* points into the parser's buffer, valid until the next feed */
} mp_frame_t;

typedef struct {
  uint8_t buf[MP_MAX_ENCODED];
  uint8_t len;
  uint8_t overflow;
} mp_parser_t;

/* mp_parser_feed results: nothing yet, a good frame, or one of the framing MP_ERR_* codes. */
#define MP_PARSE_NONE 0x00
#define MP_PARSE_FRAME 0xFF

void mp_parser_init(mp_parser_t *p);

/* Feed one byte. On MP_PARSE_FRAME *frame is filled; on an error code the parser has already
 * resynchronised. Checks, in order: OVERSIZE, BAD_COBS, TOO_SHORT, BAD_CRC. */
uint8_t mp_parser_feed(mp_parser_t *p, uint8_t byte, mp_frame_t *frame);

/* A host-to-device message after its payload has been checked. */
typedef struct {
  uint8_t type;
  uint8_t tag;
  uint16_t seq;
  uint32_t duration_ms;
  uint16_t timeout_ms;
  uint16_t pulse_us[MP_CHANNELS];
} mp_request_t;

/* Check type, payload length and field ranges of a good frame. Returns 0 and fills *req, or an
 * MP_ERR_* code (UNKNOWN_TYPE, BAD_LENGTH, BAD_VALUE) with *detail = offending field index. */
uint8_t mp_decode_request(const mp_frame_t *frame, mp_request_t *req, uint8_t *detail);

/* 0 if every stop pulse lies in MP_STOP_MIN_US..MP_STOP_MAX_US, else MP_ERR_BAD_VALUE with
 * *detail = the first channel outside. */
uint8_t mp_check_stop_pulses(const uint16_t *pulse_us, uint8_t *detail);

/* Encode one frame with its trailing delimiter into out (room for MP_MAX_ENCODED + 1 bytes).
 * Returns the number of bytes, or 0 if payload_len > MP_MAX_PAYLOAD. */
size_t mp_encode_frame(uint8_t type, uint8_t tag, const uint8_t *payload, uint8_t payload_len,
                       uint8_t *out);

static inline void mp_put_u16(uint8_t *p, uint16_t v) {
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
}
static inline void mp_put_u32(uint8_t *p, uint32_t v) {
  mp_put_u16(p, (uint16_t)v);
  mp_put_u16(p + 2, (uint16_t)(v >> 16));
}
static inline uint16_t mp_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static inline uint32_t mp_get_u32(const uint8_t *p) {
  return (uint32_t)mp_get_u16(p) | ((uint32_t)mp_get_u16(p + 2) << 16);
}

#ifdef __cplusplus
}
#endif

#endif
