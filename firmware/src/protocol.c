/* See protocol.h. */
#include "protocol.h"

uint16_t mp_crc16(const uint8_t *data, size_t len) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < len; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
  }
  return crc;
}

size_t mp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out) {
  size_t code_at = 0;
  size_t w = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < len; ++i) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = w++;
      code = 1;
    } else {
      out[w++] = in[i];
      if (++code == 0xFF) {
        out[code_at] = code;
        code_at = w++;
        code = 1;
      }
    }
  }
  out[code_at] = code;
  return w;
}

uint8_t mp_cobs_decode_inplace(uint8_t *buf, size_t len, size_t *out_len) {
  size_t r = 0;
  size_t w = 0;
  while (r < len) {
    uint8_t code = buf[r];
    if (code == 0 || r + code > len) {
      return MP_ERR_BAD_COBS;
    }
    ++r;
    for (uint8_t k = 1; k < code; ++k) {
      if (buf[r] == 0) {
        return MP_ERR_BAD_COBS;
      }
      buf[w++] = buf[r++];
    }
    if (code != 0xFF && r < len) {
      buf[w++] = 0;
    }
  }
  *out_len = w;
  return 0;
}

void mp_parser_init(mp_parser_t *p) {
  p->len = 0;
  p->overflow = 0;
}

uint8_t mp_parser_feed(mp_parser_t *p, uint8_t byte, mp_frame_t *frame) {
  if (byte != MP_DELIMITER) {
    if (p->len < MP_MAX_ENCODED) {
      p->buf[p->len++] = byte;
    } else {
      p->overflow = 1;
    }
    return MP_PARSE_NONE;
  }
  uint8_t len = p->len;
  uint8_t overflow = p->overflow;
  mp_parser_init(p);
  if (overflow) {
    return MP_ERR_OVERSIZE;
  }
  if (len == 0) {
    return MP_PARSE_NONE;
  }
  size_t n = 0;
  if (mp_cobs_decode_inplace(p->buf, len, &n) != 0) {
    return MP_ERR_BAD_COBS;
  }
  if (n < MP_MIN_DECODED) {
    return MP_ERR_TOO_SHORT;
  }
  uint16_t crc = mp_get_u16(p->buf + n - 2);
  if (crc != mp_crc16(p->buf, n - 2)) {
    return MP_ERR_BAD_CRC;
  }
  frame->type = p->buf[0];
  frame->tag = p->buf[1];
  frame->payload = p->buf + 2;
  frame->payload_len = (uint8_t)(n - 4);
  return MP_PARSE_FRAME;
}

static uint8_t check_pulses(const uint8_t *p, uint16_t *out, uint8_t *detail) {
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
    uint16_t v = mp_get_u16(p + 2 * i);
    if (v < MP_PULSE_MIN_US || v > MP_PULSE_MAX_US) {
      *detail = i;
      return MP_ERR_BAD_VALUE;
    }
    out[i] = v;
  }
  return 0;
}

uint8_t mp_check_stop_pulses(const uint16_t *pulse_us, uint8_t *detail) {
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
    if (pulse_us[i] < MP_STOP_MIN_US || pulse_us[i] > MP_STOP_MAX_US) {
      *detail = i;
      return MP_ERR_BAD_VALUE;
    }
  }
  return 0;
}

static uint8_t expected_length(uint8_t type) {
  switch (type) {
    case MP_HELLO:
    case MP_START:
    case MP_STOP:
    case MP_CLEAR:
    case MP_STATUS:
    case MP_HEARTBEAT:
      return 0;
    case MP_SET_PULSES:
    case MP_SET_STOP_PULSES:
    case MP_STORE_STOP_PULSES:
      return MP_LEN_PULSES;
    case MP_QUEUE_SEGMENT:
      return MP_LEN_QUEUE_SEGMENT;
    case MP_SET_WATCHDOG:
      return MP_LEN_SET_WATCHDOG;
    default:
      return 0xFF;
  }
}

uint8_t mp_decode_request(const mp_frame_t *frame, mp_request_t *req, uint8_t *detail) {
  *detail = 0;
  uint8_t want = expected_length(frame->type);
  if (want == 0xFF) {
    return MP_ERR_UNKNOWN_TYPE;
  }
  if (frame->payload_len != want) {
    return MP_ERR_BAD_LENGTH;
  }
  const uint8_t *p = frame->payload;
  req->type = frame->type;
  req->tag = frame->tag;
  switch (frame->type) {
    case MP_SET_PULSES:
      return check_pulses(p, req->pulse_us, detail);
    case MP_SET_STOP_PULSES:
    case MP_STORE_STOP_PULSES: {
      const uint8_t err = check_pulses(p, req->pulse_us, detail);
      if (err != 0) {
        return err;
      }
      return mp_check_stop_pulses(req->pulse_us, detail);
    }
    case MP_QUEUE_SEGMENT: {
      req->seq = mp_get_u16(p);
      req->duration_ms = mp_get_u32(p + 2);
      if (req->duration_ms < MP_DURATION_MIN_MS || req->duration_ms > MP_DURATION_MAX_MS) {
        *detail = MP_DETAIL_DURATION;
        return MP_ERR_BAD_VALUE;
      }
      return check_pulses(p + 6, req->pulse_us, detail);
    }
    case MP_SET_WATCHDOG:
      req->timeout_ms = mp_get_u16(p);
      if (req->timeout_ms < MP_WATCHDOG_MIN_MS || req->timeout_ms > MP_WATCHDOG_MAX_MS) {
        *detail = MP_DETAIL_TIMEOUT;
        return MP_ERR_BAD_VALUE;
      }
      return 0;
    default:
      return 0;
  }
}

size_t mp_encode_frame(uint8_t type, uint8_t tag, const uint8_t *payload, uint8_t payload_len,
                       uint8_t *out) {
  uint8_t body[MP_MAX_DECODED];
  if (payload_len > MP_MAX_PAYLOAD) {
    return 0;
  }
  body[0] = type;
  body[1] = tag;
  for (uint8_t i = 0; i < payload_len; ++i) {
    body[2 + i] = payload[i];
  }
  size_t n = 2u + payload_len;
  mp_put_u16(body + n, mp_crc16(body, n));
  n += 2;
  size_t w = mp_cobs_encode(body, n, out);
  out[w++] = MP_DELIMITER;
  return w;
}
