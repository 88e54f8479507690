/* Four-channel servo pulse generator and on-board segment queue on Timer1 (ATmega328P).
 *
 * Timer1 free-runs at 2 MHz (prescaler 8: 0.5 us a tick). Each servo frame lasts exactly
 * SERVO_FRAME_TICKS; channel 0 rises at the frame start and each next channel rises when the
 * previous one falls. The compare-A interrupt fires SERVO_LEAD_TICKS before every edge and waits,
 * interrupts off, for the edge's exact tick before writing PORTB, so another interrupt that delays
 * the entry (UART, millis) does not move the edge.
 *
 * Pin map (Uno): wheel 1 = D8 (PB0), wheel 2 = D9 (PB1), wheel 3 = D10 (PB2), wheel 4 = D11 (PB3).
 */
#ifndef MOBIPULATOR_SERVO_TIMER_H
#define MOBIPULATOR_SERVO_TIMER_H

#include <stdint.h>

#include "protocol_constants.h"

#define SERVO_TICKS_PER_US 2
#define SERVO_FRAME_TICKS 40000U /* 20 ms */
#ifndef SERVO_LEAD_TICKS
#define SERVO_LEAD_TICKS 40U /* 20 us: longer than any other ISR plus cli section */
#endif
#define SERVO_TICKS_PER_MS 2000UL

typedef struct {
  uint16_t ticks[MP_CHANNELS];
  uint32_t duration_ticks;
  uint16_t seq;
} servo_segment_t;

/* Take over Timer1 and PB0-PB3 (driven low); the first frame starts about 1 ms later. With
 * stop_us (four stop pulses, us) the frames carry those from the first one; with a null pointer
 * the outputs stay off (no pulses) until servo_set_stop_pulses. */
void servo_begin(const uint16_t *stop_us);

/* Firmware time in Timer1 ticks (wraps every 35.8 minutes: compare differences only). */
uint32_t servo_now_ticks(void);
/* Firmware time in ms since the first servo frame (wraps after 49 days). */
uint32_t servo_now_ms(void);

/* Outputs from the next frame on; ignored (returns 0) while the queue runs or a start is pending,
 * or while the outputs are off. */
uint8_t servo_set_pulses(const uint16_t *pulse_us);
/* Stop pulses; applied at once to the outputs when nothing runs; turns the outputs on. */
void servo_set_stop_pulses(const uint16_t *pulse_us);
/* 1 once stop pulses are known (from servo_begin or servo_set_stop_pulses). */
uint8_t servo_outputs_on(void);
/* 1 while a wheel may turn: the queue runs, or an output (from the next frame on) is not at its
 * stop pulse. The link watchdog covers exactly these states. */
uint8_t servo_moving(void);
/* All outputs to the stop pulses from the next frame; queue and running segment dropped. */
void servo_stop(void);
/* Drop the queued segments that have not started. */
void servo_clear(void);
/* Append a segment; returns 0 if the queue is full. */
uint8_t servo_queue(uint16_t seq, uint32_t duration_ms, const uint16_t *pulse_us);
/* Run the queue from the next frame; returns 0 if there is nothing to run or the outputs are off. */
uint8_t servo_start(void);

uint8_t servo_queue_depth(void);
uint8_t servo_state(void);   /* MP_STATE_* */
uint16_t servo_seq(void);    /* running or last run segment, MP_NO_SEQ before any */
void servo_current_pulses(uint16_t *pulse_us);
/* Returns 1 once after the queue ran empty while running; *seq gets the last segment's seq. */
uint8_t servo_take_done(uint16_t *seq);

#endif
