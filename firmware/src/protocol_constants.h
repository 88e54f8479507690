/* Byte codes and limits of the mobipulator serial protocol, version 2 (docs/PROTOCOL.md).
 *
 * The single C definition of every code; src/mobipulator/hardware/protocol.py mirrors it and a
 * test compares the two. Plain C: included by the firmware and by native host test programs.
 */
#ifndef MOBIPULATOR_PROTOCOL_CONSTANTS_H
#define MOBIPULATOR_PROTOCOL_CONSTANTS_H

#define MP_PROTOCOL_VERSION 2 /* bumped on any incompatible change of this file's meaning */
#define MP_FW_MAJOR 2         /* firmware version, reported apart from the protocol version */
#define MP_FW_MINOR 0
#define MP_FW_PATCH 0

/* Framing */
#define MP_DELIMITER 0x00   /* ends every COBS frame; never appears inside one */
#define MP_MAX_PAYLOAD 32   /* bytes of payload after type and tag */
#define MP_MAX_DECODED 36   /* type + tag + payload + CRC-16 */
#define MP_MAX_ENCODED 37   /* COBS adds one byte per started 254 */
#define MP_MIN_DECODED 4    /* type + tag + CRC-16: anything shorter is truncated */

/* Message types, host to device (0x01-0x7F) */
#define MP_HELLO 0x01           /* no payload; answered by MP_HELLO_REPLY */
#define MP_SET_PULSES 0x02      /* u16 pulse_us[4]; outputs from the next servo frame */
#define MP_QUEUE_SEGMENT 0x03   /* u16 seq, u32 duration_ms, u16 pulse_us[4]; appended to queue */
#define MP_START 0x04           /* no payload; run the queue from the next servo frame */
#define MP_STOP 0x05            /* no payload; stop pulses on all channels, queue dropped */
#define MP_CLEAR 0x06           /* no payload; drop queued segments that have not started */
#define MP_STATUS 0x07          /* no payload; answered by MP_STATUS_REPLY */
#define MP_HEARTBEAT 0x08       /* no payload; only feeds the link watchdog */
#define MP_SET_WATCHDOG 0x09    /* u16 timeout_ms */
#define MP_SET_STOP_PULSES 0x0A /* u16 pulse_us[4]: each servo's stop (neutral) pulse; outputs on */
#define MP_STORE_STOP_PULSES 0x0B /* u16 pulse_us[4]: as SET_STOP_PULSES, and kept in EEPROM */

/* Message types, device to host (0x80-0xFF) */
#define MP_ACK 0x80          /* u8 request_type, u8 queue_depth, u8 queue_free */
#define MP_NACK 0x81         /* u8 request_type, u8 error, u8 detail */
#define MP_HELLO_REPLY 0x82  /* u8 protocol, fw major, minor, patch, channels, queue cap, max payload,
                                reset cause; u32 time_ms; u16 stop_min_us, stop_max_us */
#define MP_READY 0x83        /* same payload as MP_HELLO_REPLY; unsolicited once after boot */
#define MP_STATUS_REPLY 0x84 /* 26 bytes, see docs/PROTOCOL.md */
#define MP_EVENT 0x85        /* u8 event, u16 seq, u32 time_ms; unsolicited */

/* Payload lengths */
#define MP_LEN_PULSES 8
#define MP_LEN_QUEUE_SEGMENT 14
#define MP_LEN_SET_WATCHDOG 2
#define MP_LEN_ACK 3
#define MP_LEN_NACK 3
#define MP_LEN_HELLO_REPLY 16
#define MP_LEN_STATUS_REPLY 26
#define MP_LEN_EVENT 7

/* NACK error codes */
#define MP_ERR_BAD_COBS 0x01     /* a COBS code byte points past the end of the frame */
#define MP_ERR_TOO_SHORT 0x02    /* fewer than MP_MIN_DECODED decoded bytes */
#define MP_ERR_BAD_CRC 0x03      /* CRC-16/CCITT-FALSE mismatch */
#define MP_ERR_OVERSIZE 0x04     /* more than MP_MAX_ENCODED bytes before the delimiter */
#define MP_ERR_UNKNOWN_TYPE 0x05 /* good CRC, type is no host-to-device type */
#define MP_ERR_BAD_LENGTH 0x06   /* good CRC, wrong payload length for the type */
#define MP_ERR_BAD_VALUE 0x07    /* a field out of range; detail = field index */
#define MP_ERR_QUEUE_FULL 0x08   /* queue full (busy); nothing queued is lost */
#define MP_ERR_BAD_STATE 0x09    /* command does not fit the state */
#define MP_ERR_EEPROM 0x0A       /* the EEPROM did not read back what was written */

/* NACK detail for MP_ERR_BAD_VALUE: 0-3 = the pulse channel, else: */
#define MP_DETAIL_DURATION 4 /* duration_ms of MP_QUEUE_SEGMENT */
#define MP_DETAIL_TIMEOUT 5  /* timeout_ms of MP_SET_WATCHDOG */

/* EVENT codes */
#define MP_EVENT_WATCHDOG_STOP 1 /* link silent for the watchdog timeout: all servos stopped */
#define MP_EVENT_QUEUE_DONE 2    /* the last queued segment ended: all servos at stop pulse */

/* STATUS_REPLY.state */
#define MP_STATE_IDLE 0
#define MP_STATE_RUNNING 1
#define MP_STATE_START_PENDING 2

/* STATUS_REPLY.flags bits */
#define MP_FLAG_WATCHDOG_TRIPPED 0x01
#define MP_FLAG_QUEUE_UNDERRUN 0x02
#define MP_FLAG_WATCHDOG_ARMED 0x04  /* an output is not at its stop pulse, or the queue runs */
#define MP_FLAG_OUTPUTS_OFF 0x08     /* no pulses at all: no stop pulses known since the reset */
#define MP_FLAG_STOPS_FROM_EEPROM 0x10 /* the stop pulses in use are the ones kept in EEPROM */

/* Limits */
#define MP_CHANNELS 4
#define MP_QUEUE_CAPACITY 16
#define MP_PULSE_MIN_US 500
#define MP_PULSE_MAX_US 2500
/* Stop pulses outside this band are refused (BAD_VALUE, detail = channel) and never read from
 * the EEPROM: a stop pulse far from every real servo's neutral spins a wheel. Build with
 * EXTRA_DEFS="-DMP_STOP_MIN_US=... -DMP_STOP_MAX_US=..." for servos centred elsewhere. */
#ifndef MP_STOP_MIN_US
#define MP_STOP_MIN_US 1300
#endif
#ifndef MP_STOP_MAX_US
#define MP_STOP_MAX_US 1700
#endif
#define MP_DURATION_MIN_MS 1UL
#define MP_DURATION_MAX_MS 600000UL
#define MP_WATCHDOG_MIN_MS 20
#define MP_WATCHDOG_MAX_MS 10000
#define MP_WATCHDOG_DEFAULT_MS 250
#define MP_NO_SEQ 0xFFFF

/* EEPROM record of the stop pulses, at address 0: u8 magic, u8 layout version, u16 pulse_us[4],
 * u16 CRC-16/CCITT-FALSE of the 10 bytes before it. Anything else (a blank 0xFF chip) is no
 * record: the outputs then stay off after a reset until the host sets the stop pulses. */
#define MP_EEPROM_MAGIC 0x4D
#define MP_EEPROM_LAYOUT 1
#define MP_EEPROM_ADDRESS 0
#define MP_EEPROM_BYTES 12

#endif
