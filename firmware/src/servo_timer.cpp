/* See servo_timer.h. */
#include "servo_timer.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#define SERVO_MASK 0x0F /* PB0-PB3 */
#define QUEUE_MASK (MP_QUEUE_CAPACITY - 1)

#if (MP_QUEUE_CAPACITY & QUEUE_MASK) != 0 || MP_QUEUE_CAPACITY > 128
#error "queue capacity must be a power of two no larger than 128 (u8 indexes wrap)"
#endif

/* Edge schedule: written and read only by the ISR (and servo_begin before it is enabled). */
static uint16_t edge_tick;      /* Timer1 tick of the next edge */
static uint8_t edge_index;      /* 0 = frame start (ch 0 rises), i = ch i-1 falls and ch i rises */
static uint16_t frame_ticks[MP_CHANNELS]; /* widths of the frame being output */

/* Shared with the main loop: multi-byte values touched only with interrupts off. */
static volatile uint32_t frame_base;  /* 32-bit tick of the current frame's start */
static volatile uint32_t frame_count; /* frames since servo_begin */
static volatile uint16_t out_ticks[MP_CHANNELS]; /* widths for the next frame */
static volatile uint16_t stop_ticks[MP_CHANNELS];
static servo_segment_t queue[MP_QUEUE_CAPACITY];
static volatile uint8_t q_head; /* advanced by the ISR */
static volatile uint8_t q_tail; /* advanced by the main loop */
static volatile uint8_t state = MP_STATE_IDLE;
static volatile uint32_t seg_end; /* 32-bit tick at which the running segment ends */
static volatile uint16_t cur_seq = MP_NO_SEQ;
static volatile uint8_t done_pending;
/* 0 after a reset until stop pulses are known: the pins stay low, no pulse at all. */
static volatile uint8_t outputs_on;
/* outputs_on as of the current frame's start: pulses begin with a whole frame, never mid-frame. */
static volatile uint8_t frame_on;

static void frame_start(uint32_t t0) {
  if (state == MP_STATE_START_PENDING) {
    state = MP_STATE_RUNNING;
    seg_end = t0; /* t0 + sum of durations, by accumulation of exact durations below */
  }
  if (state == MP_STATE_RUNNING) {
    /* Bounded by the queue capacity: each pass consumes a segment or leaves. */
    while ((int32_t)(t0 - seg_end) >= 0) {
      if (q_head == q_tail) {
        state = MP_STATE_IDLE;
        for (uint8_t i = 0; i < MP_CHANNELS; ++i) out_ticks[i] = stop_ticks[i];
        done_pending = 1;
        break;
      }
      const servo_segment_t *s = &queue[q_head & QUEUE_MASK];
      seg_end += s->duration_ticks;
      cur_seq = s->seq;
      for (uint8_t i = 0; i < MP_CHANNELS; ++i) out_ticks[i] = s->ticks[i];
      q_head = q_head + 1;
    }
  }
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) frame_ticks[i] = out_ticks[i];
}

ISR(TIMER1_COMPA_vect) {
  const uint16_t t = edge_tick;
  const uint8_t idx = edge_index;
  if (idx == 0) frame_on = outputs_on;
  const uint8_t bits = (idx < MP_CHANNELS && frame_on) ? (uint8_t)(1u << idx) : 0;
  /* Wait for the exact tick: the entry latency is absorbed here, not added to the edge. */
  while ((int16_t)(TCNT1 - t) < 0) {
  }
  PORTB = (PORTB & (uint8_t)~SERVO_MASK) | bits;

  uint16_t next;
  if (idx == 0) {
    frame_base = frame_base + SERVO_FRAME_TICKS;
    frame_count = frame_count + 1;
    frame_start(frame_base);
    next = t + frame_ticks[0];
  } else if (idx < MP_CHANNELS) {
    next = t + frame_ticks[idx];
  } else {
    /* The frame start is t0 + SERVO_FRAME_TICKS, from the 32-bit base: no drift. */
    next = (uint16_t)frame_base + SERVO_FRAME_TICKS;
  }
  edge_index = (idx < MP_CHANNELS) ? idx + 1 : 0;
  edge_tick = next;
  OCR1A = next - SERVO_LEAD_TICKS;
}

void servo_begin(const uint16_t *stop_us) {
  outputs_on = stop_us != 0;
  frame_on = outputs_on;
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
    /* With the outputs off the widths only time the (silent) frame; 1500 us keeps it regular. */
    stop_ticks[i] = (stop_us ? stop_us[i] : 1500U) * SERVO_TICKS_PER_US;
    out_ticks[i] = stop_ticks[i];
    frame_ticks[i] = stop_ticks[i];
  }
  PORTB &= (uint8_t)~SERVO_MASK;
  DDRB |= SERVO_MASK;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    TIMSK1 = 0;
    TCCR1A = 0; /* normal mode, output-compare pins disconnected: the ISR drives PB0-PB3 */
    TCCR1B = 0;
    TCNT1 = 0;
    const uint16_t first = 2000; /* 1 ms from now */
    /* frame_base is the start of the frame before the first one, so that the ISR's += lands. */
    frame_base = (uint32_t)first - SERVO_FRAME_TICKS;
    frame_count = 0;
    edge_index = 0;
    edge_tick = first;
    OCR1A = first - SERVO_LEAD_TICKS;
    TIFR1 = _BV(OCF1A) | _BV(OCF1B) | _BV(TOV1) | _BV(ICF1);
    TIMSK1 = _BV(OCIE1A);
    TCCR1B = _BV(CS11); /* clk/8 */
  }
}

uint32_t servo_now_ticks(void) {
  uint16_t t;
  uint32_t base;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    t = TCNT1;
    base = frame_base;
  }
  /* Elapsed ticks since the frame start, valid for 32 ms: the ISR advances the base every 20. */
  return base + (uint16_t)(t - (uint16_t)base);
}

uint32_t servo_now_ms(void) {
  uint16_t t;
  uint32_t base;
  uint32_t frames;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    t = TCNT1;
    base = frame_base;
    frames = frame_count;
  }
  if (frames == 0) {
    return 0;
  }
  const uint16_t elapsed = (uint16_t)(t - (uint16_t)base);
  return (frames - 1) * 20UL + elapsed / SERVO_TICKS_PER_MS;
}

uint8_t servo_set_pulses(const uint16_t *pulse_us) {
  uint8_t ok = 0;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (state == MP_STATE_IDLE && outputs_on) {
      for (uint8_t i = 0; i < MP_CHANNELS; ++i) out_ticks[i] = pulse_us[i] * SERVO_TICKS_PER_US;
      ok = 1;
    }
  }
  return ok;
}

void servo_set_stop_pulses(const uint16_t *pulse_us) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    /* Outputs that were off start at the stop pulses: the first pulses after a reset. */
    uint8_t at_stop = state == MP_STATE_IDLE;
    for (uint8_t i = 0; i < MP_CHANNELS; ++i) at_stop = at_stop && out_ticks[i] == stop_ticks[i];
    at_stop = at_stop || !outputs_on;
    for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
      stop_ticks[i] = pulse_us[i] * SERVO_TICKS_PER_US;
      if (at_stop) out_ticks[i] = stop_ticks[i];
    }
    outputs_on = 1;
  }
}

uint8_t servo_outputs_on(void) { return outputs_on; }

uint8_t servo_moving(void) {
  uint8_t moving = 0;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    moving = state != MP_STATE_IDLE;
    for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
      moving = moving || out_ticks[i] != stop_ticks[i];
    }
    moving = moving && outputs_on;
  }
  return moving;
}

void servo_stop(void) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    state = MP_STATE_IDLE;
    q_tail = q_head;
    for (uint8_t i = 0; i < MP_CHANNELS; ++i) out_ticks[i] = stop_ticks[i];
  }
}

void servo_clear(void) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { q_tail = q_head; }
}

uint8_t servo_queue(uint16_t seq, uint32_t duration_ms, const uint16_t *pulse_us) {
  const uint8_t tail = q_tail;
  if ((uint8_t)(tail - q_head) >= MP_QUEUE_CAPACITY) {
    return 0;
  }
  /* The slot at tail is not visible to the ISR until q_tail moves, a single-byte store. */
  servo_segment_t *s = &queue[tail & QUEUE_MASK];
  for (uint8_t i = 0; i < MP_CHANNELS; ++i) s->ticks[i] = pulse_us[i] * SERVO_TICKS_PER_US;
  s->duration_ticks = duration_ms * SERVO_TICKS_PER_MS;
  s->seq = seq;
  q_tail = tail + 1;
  return 1;
}

uint8_t servo_start(void) {
  uint8_t ok = 1;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (state == MP_STATE_IDLE) {
      if (q_head == q_tail || !outputs_on) {
        ok = 0;
      } else {
        state = MP_STATE_START_PENDING;
      }
    }
  }
  return ok;
}

uint8_t servo_queue_depth(void) { return (uint8_t)(q_tail - q_head); }

uint8_t servo_state(void) { return state; }

uint16_t servo_seq(void) {
  uint16_t s;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { s = cur_seq; }
  return s;
}

void servo_current_pulses(uint16_t *pulse_us) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    for (uint8_t i = 0; i < MP_CHANNELS; ++i) {
      pulse_us[i] = frame_on ? frame_ticks[i] / SERVO_TICKS_PER_US : 0;
    }
  }
}

uint8_t servo_take_done(uint16_t *seq) {
  uint8_t d;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    d = done_pending;
    done_pending = 0;
    *seq = cur_seq;
  }
  return d;
}
