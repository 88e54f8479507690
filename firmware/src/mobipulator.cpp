/* mobipulator firmware for the Arduino Uno: docs/PROTOCOL.md over the USB serial port, four
 * servo outputs (servo_timer.h), an on-board segment queue and a link watchdog.
 *
 * loop() never waits: it drains the bytes the UART interrupt has buffered, answers each frame
 * only if the transmit buffer has room, and checks the watchdog.
 */
#include <Arduino.h>
#include <avr/eeprom.h>
#include <avr/wdt.h>

#include "protocol.h"
#include "servo_timer.h"

#define BAUD 115200
#define RX_BYTES_PER_LOOP 64 /* one UART buffer's worth, so a flood cannot starve the watchdog */

static mp_parser_t parser;
static uint8_t tx_buf[MP_MAX_ENCODED + 1];
static uint8_t reset_cause;
static uint16_t watchdog_ms = MP_WATCHDOG_DEFAULT_MS;
static uint8_t flags;
static uint8_t stops_from_eeprom;  /* the stop pulses in use are the EEPROM record's */
static uint8_t stored_valid;       /* the EEPROM holds an intact record: stored[] */
static uint16_t stored[MP_CHANNELS];

static uint8_t same_as_stored(const uint16_t *pulse_us) {
  uint8_t same = stored_valid;
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) same = same && pulse_us[i] == stored[i];
  return same;
}
static uint32_t last_good_tick;
static uint16_t frames_ok;
static uint16_t frames_bad;
static uint16_t tx_dropped;

/* Runs before main(): after a watchdog reset the AVR watchdog stays on at 16 ms. */
static uint8_t mcusr_at_boot __attribute__((section(".noinit")));
void early_boot(void) __attribute__((naked, used, section(".init3")));
void early_boot(void) {
  mcusr_at_boot = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

static void send(uint8_t type, uint8_t tag, const uint8_t *payload, uint8_t len) {
  const size_t n = mp_encode_frame(type, tag, payload, len, tx_buf);
  if (n == 0 || (size_t)Serial.availableForWrite() < n) {
    ++tx_dropped;
    return;
  }
  Serial.write(tx_buf, n);
}

static void send_ack(uint8_t tag, uint8_t request_type) {
  const uint8_t depth = servo_queue_depth();
  const uint8_t p[MP_LEN_ACK] = {request_type, depth, (uint8_t)(MP_QUEUE_CAPACITY - depth)};
  send(MP_ACK, tag, p, sizeof p);
}

static void send_nack(uint8_t tag, uint8_t request_type, uint8_t error, uint8_t detail) {
  const uint8_t p[MP_LEN_NACK] = {request_type, error, detail};
  send(MP_NACK, tag, p, sizeof p);
}

static void send_hello(uint8_t type, uint8_t tag) {
  uint8_t p[MP_LEN_HELLO_REPLY] = {MP_PROTOCOL_VERSION, MP_FW_MAJOR,       MP_FW_MINOR,
                                   MP_FW_PATCH,         MP_CHANNELS,       MP_QUEUE_CAPACITY,
                                   MP_MAX_PAYLOAD,      reset_cause};
  mp_put_u32(p + 8, servo_now_ms());
  mp_put_u16(p + 12, MP_STOP_MIN_US);
  mp_put_u16(p + 14, MP_STOP_MAX_US);
  send(type, tag, p, sizeof p);
}

/* The EEPROM record (protocol_constants.h): 1 and the four stop pulses if it is intact. */
static uint8_t eeprom_load(uint16_t *pulse_us) {
  uint8_t rec[MP_EEPROM_BYTES];
  eeprom_read_block(rec, (const void *)MP_EEPROM_ADDRESS, sizeof rec);
  if (rec[0] != MP_EEPROM_MAGIC || rec[1] != MP_EEPROM_LAYOUT ||
      mp_get_u16(rec + 10) != mp_crc16(rec, 10)) {
    return 0;
  }
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) pulse_us[i] = mp_get_u16(rec + 2 + 2 * i);
  uint8_t detail;
  return mp_check_stop_pulses(pulse_us, &detail) == 0;
}

/* Writes the record (only the bytes that differ: about 3.4 ms each) and reads it back. */
static uint8_t eeprom_store(const uint16_t *pulse_us) {
  uint8_t rec[MP_EEPROM_BYTES];
  rec[0] = MP_EEPROM_MAGIC;
  rec[1] = MP_EEPROM_LAYOUT;
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) mp_put_u16(rec + 2 + 2 * i, pulse_us[i]);
  mp_put_u16(rec + 10, mp_crc16(rec, 10));
  eeprom_update_block(rec, (void *)MP_EEPROM_ADDRESS, sizeof rec);
  uint16_t back[MP_CHANNELS];
  if (!eeprom_load(back)) {
    return 0;
  }
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
    if (back[i] != pulse_us[i]) return 0;
  }
  return 1;
}

static void send_status(uint8_t tag) {
  uint8_t p[MP_LEN_STATUS_REPLY];
  uint16_t pulses[MP_CHANNELS];
  const uint8_t depth = servo_queue_depth();
  servo_current_pulses(pulses);
  p[0] = servo_state();
  p[1] = flags | (servo_moving() ? MP_FLAG_WATCHDOG_ARMED : 0) |
         (servo_outputs_on() ? 0 : MP_FLAG_OUTPUTS_OFF) |
         (stops_from_eeprom ? MP_FLAG_STOPS_FROM_EEPROM : 0);
  p[2] = depth;
  p[3] = (uint8_t)(MP_QUEUE_CAPACITY - depth);
  mp_put_u16(p + 4, servo_seq());
  mp_put_u32(p + 6, servo_now_ms());
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) mp_put_u16(p + 10 + 2 * i, pulses[i]);
  mp_put_u16(p + 18, frames_ok);
  mp_put_u16(p + 20, frames_bad);
  mp_put_u16(p + 22, tx_dropped);
  mp_put_u16(p + 24, watchdog_ms);
  send(MP_STATUS_REPLY, tag, p, sizeof p);
}

static void send_event(uint8_t event, uint16_t seq) {
  uint8_t p[MP_LEN_EVENT];
  p[0] = event;
  mp_put_u16(p + 1, seq);
  mp_put_u32(p + 3, servo_now_ms());
  send(MP_EVENT, 0, p, sizeof p);
}

static void handle(const mp_frame_t *frame) {
  mp_request_t req;
  uint8_t detail;
  ++frames_ok;
  last_good_tick = servo_now_ticks();
  const uint8_t err = mp_decode_request(frame, &req, &detail);
  if (err != 0) {
    send_nack(frame->tag, frame->type, err, detail);
    return;
  }
  switch (req.type) {
    case MP_HELLO:
      send_hello(MP_HELLO_REPLY, req.tag);
      return;
    case MP_STATUS:
      send_status(req.tag);
      return;
    case MP_SET_PULSES:
      if (!servo_set_pulses(req.pulse_us)) {
        send_nack(req.tag, req.type, MP_ERR_BAD_STATE, 0);
        return;
      }
      flags &= (uint8_t)~MP_FLAG_WATCHDOG_TRIPPED;
      break;
    case MP_QUEUE_SEGMENT:
      if (!servo_queue(req.seq, req.duration_ms, req.pulse_us)) {
        send_nack(req.tag, req.type, MP_ERR_QUEUE_FULL, 0);
        return;
      }
      break;
    case MP_START:
      if (!servo_start()) {
        send_nack(req.tag, req.type, MP_ERR_BAD_STATE, 0);
        return;
      }
      flags &= (uint8_t)~(MP_FLAG_WATCHDOG_TRIPPED | MP_FLAG_QUEUE_UNDERRUN);
      break;
    case MP_STOP:
      servo_stop();
      flags &= (uint8_t)~MP_FLAG_WATCHDOG_TRIPPED;
      break;
    case MP_CLEAR:
      servo_clear();
      break;
    case MP_HEARTBEAT:
      break;
    case MP_SET_WATCHDOG:
      watchdog_ms = req.timeout_ms;
      break;
    case MP_SET_STOP_PULSES:
      servo_set_stop_pulses(req.pulse_us);
      stops_from_eeprom = same_as_stored(req.pulse_us);
      break;
    case MP_STORE_STOP_PULSES:
      /* The write blocks the loop for up to 41 ms: only while nothing runs. */
      if (servo_state() != MP_STATE_IDLE) {
        send_nack(req.tag, req.type, MP_ERR_BAD_STATE, 0);
        return;
      }
      stored_valid = 0;
      if (!eeprom_store(req.pulse_us)) {
        send_nack(req.tag, req.type, MP_ERR_EEPROM, 0);
        return;
      }
      for (uint8_t i = 0; i < MP_CHANNELS; ++i) stored[i] = req.pulse_us[i];
      stored_valid = 1;
      servo_set_stop_pulses(req.pulse_us);
      stops_from_eeprom = 1;
      break;
    default:
      /* mp_decode_request accepts only the types above. */
      return;
  }
  send_ack(req.tag, req.type);
}

static void poll_serial(void) {
  mp_frame_t frame;
  for (uint8_t n = 0; n < RX_BYTES_PER_LOOP; ++n) {
    const int c = Serial.read();
    if (c < 0) {
      return;
    }
    const uint8_t r = mp_parser_feed(&parser, (uint8_t)c, &frame);
    if (r == MP_PARSE_FRAME) {
      handle(&frame);
    } else if (r != MP_PARSE_NONE) {
      ++frames_bad;
      send_nack(0, 0, r, 0);
    }
  }
}

/* Armed whenever a wheel may turn (servo_moving): whatever command made an output differ from its
 * stop pulse, SET_STOP_PULSES included, the link must stay alive or every output goes to stop. */
static void poll_watchdog(void) {
  if (!servo_moving()) {
    /* Counting starts from the frame that set a wheel moving, never from an older one. */
    last_good_tick = servo_now_ticks();
    return;
  }
  const uint32_t silent = servo_now_ticks() - last_good_tick;
  if (silent >= (uint32_t)watchdog_ms * SERVO_TICKS_PER_MS) {
    servo_stop();
    flags |= MP_FLAG_WATCHDOG_TRIPPED;
    send_event(MP_EVENT_WATCHDOG_STOP, servo_seq());
  }
}

void setup() {
  reset_cause = mcusr_at_boot;
  stored_valid = eeprom_load(stored);
  stops_from_eeprom = stored_valid;
  /* No stop pulses in the EEPROM: no pulses at all until the host sends them (docs/PROTOCOL.md,
   * Reset), never a guessed 1500 us that may creep. */
  servo_begin(stored_valid ? stored : 0);
  mp_parser_init(&parser);
  Serial.begin(BAUD);
  /* A leading delimiter ends whatever partial frame the host's decoder holds. */
  const uint8_t delimiter = MP_DELIMITER;
  Serial.write(&delimiter, 1);
  send_hello(MP_READY, 0);
  wdt_enable(WDTO_1S);
}

void loop() {
  wdt_reset();
  poll_serial();
  poll_watchdog();
  uint16_t seq;
  if (servo_take_done(&seq)) {
    flags |= MP_FLAG_QUEUE_UNDERRUN;
    send_event(MP_EVENT_QUEUE_DONE, seq);
  }
}
