/* Simulation harness: the firmware ELF in libsimavr, stepped to a target cycle by the caller
 * (Python, through ctypes), with the UART and the four servo pins observable.
 *
 * Lock-step and deterministic: nothing here looks at the wall clock. UART input is held in a
 * host-side queue and handed to the simulated UART only while it signals XON; UART output and
 * servo pin edges are recorded with their cycle and drained by the caller.
 */
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <avr_eeprom.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

#define MPSIM_PINS 4
#define IN_CAP (1u << 20)
#define OUT_CAP (1u << 16)
#define EDGE_CAP (1u << 18)

typedef struct {
  uint64_t cycle;
  uint8_t pin;
  uint8_t level;
} edge_t;

struct mpsim;
typedef struct {
  struct mpsim *sim;
  uint8_t pin;
} pin_hook_t;

typedef struct mpsim {
  avr_t *avr;
  elf_firmware_t fw;
  void (*core_reset)(avr_t *);
  uint32_t resets;

  uint8_t *in_buf; /* ring of bytes waiting for XON */
  size_t in_head, in_len;
  int xon;
  uint64_t last_input_cycle;

  uint8_t out_byte[OUT_CAP];
  uint64_t out_cycle[OUT_CAP];
  size_t out_head, out_len;
  uint64_t out_lost;

  edge_t *edges;
  size_t edge_head, edge_len;
  uint64_t edge_lost;
  uint8_t level[MPSIM_PINS];

  avr_irq_t *uart_in;
  avr_irq_t *pin_irq[MPSIM_PINS];
  pin_hook_t pin_hooks[MPSIM_PINS];
} mpsim_t;

/* avr->reset gets no user pointer: a small table maps cores to their harness. */
#define MAX_SIMS 64
static mpsim_t *g_sims[MAX_SIMS];

static mpsim_t *find_sim(const avr_t *avr) {
  for (int i = 0; i < MAX_SIMS; ++i) {
    if (g_sims[i] && g_sims[i]->avr == avr) return g_sims[i];
  }
  return NULL;
}

static void quiet_logger(avr_t *avr, const int level, const char *format, va_list ap) {
  (void)avr;
  if (level <= LOG_ERROR) {
    vfprintf(stderr, format, ap);
  }
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long) {
  (void)avr;
  (void)how_long;
}

static void count_reset(avr_t *avr) {
  mpsim_t *s = find_sim(avr);
  if (s) {
    s->resets++;
    if (s->core_reset) s->core_reset(avr);
  }
}

static void pump(mpsim_t *s) {
  while (s->xon && s->in_len > 0) {
    uint8_t b = s->in_buf[s->in_head];
    s->in_head = (s->in_head + 1) % IN_CAP;
    s->in_len--;
    s->last_input_cycle = s->avr->cycle;
    avr_raise_irq(s->uart_in, b); /* may call on_xoff before returning */
  }
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  mpsim_t *s = param;
  s->xon = 1;
  pump(s);
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  ((mpsim_t *)param)->xon = 0;
}

static void on_output(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  mpsim_t *s = param;
  if (s->out_len == OUT_CAP) {
    s->out_lost++;
    return;
  }
  size_t i = (s->out_head + s->out_len) % OUT_CAP;
  s->out_byte[i] = (uint8_t)value;
  s->out_cycle[i] = s->avr->cycle;
  s->out_len++;
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  pin_hook_t *h = param;
  mpsim_t *s = h->sim;
  uint8_t level = value ? 1 : 0;
  if (s->level[h->pin] == level) return;
  s->level[h->pin] = level;
  if (s->edge_len == EDGE_CAP) {
    s->edge_lost++;
    return;
  }
  size_t i = (s->edge_head + s->edge_len) % EDGE_CAP;
  s->edges[i].cycle = s->avr->cycle;
  s->edges[i].pin = h->pin;
  s->edges[i].level = level;
  s->edge_len++;
}

static void release(mpsim_t *s);

mpsim_t *mpsim_create(const char *elf_path, char *err, size_t errlen) {
  avr_global_logger_set(quiet_logger);
  mpsim_t *s = calloc(1, sizeof *s);
  if (!s) return NULL;
  s->in_buf = malloc(IN_CAP);
  s->edges = malloc(EDGE_CAP * sizeof(edge_t));
  if (!s->in_buf || !s->edges) {
    snprintf(err, errlen, "out of memory");
    goto fail;
  }
  if (elf_read_firmware(elf_path, &s->fw) != 0) {
    snprintf(err, errlen, "cannot read ELF %s", elf_path);
    goto fail;
  }
  /* Arduino ELFs carry no .mmcu section. */
  if (!s->fw.mmcu[0]) strcpy(s->fw.mmcu, "atmega328p");
  if (!s->fw.frequency) s->fw.frequency = 16000000;
  s->avr = avr_make_mcu_by_name(s->fw.mmcu);
  if (!s->avr) {
    snprintf(err, errlen, "unknown MCU %s", s->fw.mmcu);
    goto fail;
  }
  avr_init(s->avr);
  s->avr->log = LOG_ERROR;
  avr_load_firmware(s->avr, &s->fw);
  s->avr->frequency = s->fw.frequency;
  s->avr->sleep = no_sleep;
  int slot = 0;
  while (slot < MAX_SIMS && g_sims[slot]) ++slot;
  if (slot == MAX_SIMS) {
    snprintf(err, errlen, "more than %d simulators in one process", MAX_SIMS);
    goto fail;
  }
  g_sims[slot] = s;
  s->core_reset = s->avr->reset;
  s->avr->reset = count_reset;

  uint32_t flags = 0;
  avr_ioctl(s->avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(s->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  s->uart_in = avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          on_output, s);
  avr_irq_register_notify(avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          on_xon, s);
  avr_irq_register_notify(avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          on_xoff, s);
  for (uint8_t p = 0; p < MPSIM_PINS; ++p) {
    s->pin_hooks[p].sim = s;
    s->pin_hooks[p].pin = p;
    s->pin_irq[p] = avr_io_getirq(s->avr, AVR_IOCTL_IOPORT_GETIRQ('B'), p);
    avr_irq_register_notify(s->pin_irq[p], on_pin, &s->pin_hooks[p]);
  }
  return s;
fail:
  release(s);
  return NULL;
}

/* What avr_terminate (simavr 1.6) leaves behind of a core's IRQs: the I/O-register IRQ arrays
 * avr_iomem_getirq malloc'ed on demand (9 per register; the port B pins' among them), the
 * names and notify hooks of the IRQs embedded in the core's own structures (interrupt vectors),
 * and the pool's pointer array: 5 kB a simulated Uno (the symbol table 3 kB more; with malloc's
 * headers on some 200 blocks, 11.4 kB in all were kept per power-on). Must run before the core
 * is freed (the embedded IRQs live in it). */
static void free_irqs(avr_t *avr) {
  for (int a = 0; a < MAX_IOs; ++a) {
    if (avr->io[a].irq) {
      avr_free_irq(avr->io[a].irq, 9);
      avr->io[a].irq = NULL;
    }
  }
  avr_irq_pool_t *pool = &avr->irq_pool;
  for (int i = 0; i < pool->count; ++i) {
    avr_irq_t *irq = pool->irq[i];
    if (!irq) continue;
    /* Only the head of a malloc'ed array may be passed to free(): what is still here is
     * embedded in the core (the malloc'ed arrays were freed above or by avr_terminate). */
    irq->flags &= ~IRQ_FLAG_ALLOC;
    avr_free_irq(irq, 1); /* its name and hooks; takes it out of the pool */
  }
  free(pool->irq);
  pool->irq = NULL;
  pool->count = 0;
}

/* The symbol table elf_read_firmware read (one malloc per symbol, and the array). */
static void free_firmware_symbols(elf_firmware_t *fw) {
  for (uint32_t i = 0; i < fw->symbolcount; ++i) free(fw->symbol[i]);
  free(fw->symbol);
  fw->symbol = NULL;
  fw->symbolcount = 0;
}

/* Everything a simulator holds, whatever point mpsim_create reached (calloc'ed: NULL is free). */
static void release(mpsim_t *s) {
  if (s->avr) {
    avr_terminate(s->avr);
    /* avr_terminate frees the core's flash and data but neither the core itself (malloc'ed by
     * avr_core_allocate) nor the firmware image elf_read_firmware read into s->fw (its flash,
     * EEPROM, fuse and lock bytes): about 33 kB a simulated Uno, which a soak of hundreds of
     * power-ons saw as resident memory that only grew. */
    free_irqs(s->avr);
    free(s->avr);
  }
  free_firmware_symbols(&s->fw);
  free(s->fw.flash);
  free(s->fw.eeprom);
  free(s->fw.fuse);
  free(s->fw.lockbits);
  free(s->in_buf);
  free(s->edges);
  free(s);
}

void mpsim_destroy(mpsim_t *s) {
  if (!s) return;
  for (int i = 0; i < MAX_SIMS; ++i) {
    if (g_sims[i] == s) g_sims[i] = NULL;
  }
  release(s);
}

uint64_t mpsim_cycle(const mpsim_t *s) { return s->avr->cycle; }
uint32_t mpsim_frequency(const mpsim_t *s) { return s->avr->frequency; }
uint32_t mpsim_pc(const mpsim_t *s) { return s->avr->pc; }
uint32_t mpsim_resets(const mpsim_t *s) { return s->resets; }
int mpsim_state(const mpsim_t *s) { return s->avr->state; }

/* Run until the cycle counter reaches target; returns the core state (cpu_Done / cpu_Crashed
 * stop the run early). */
int mpsim_run_until(mpsim_t *s, uint64_t target) {
  int state = s->avr->state;
  while (s->avr->cycle < target) {
    state = avr_run(s->avr);
    if (state == cpu_Done || state == cpu_Crashed) break;
    if (s->xon && s->in_len) pump(s);
  }
  return state;
}

/* External reset (as the DTR line does on a real Uno).
 *
 * On the chip, reset tri-states every I/O pin at once, so a servo line (pulled low by the servo's
 * input) falls at the reset: a pulse in progress is cut short. simavr's avr_reset only clears the
 * port registers and tells no one; the pin would read high until the firmware writes PORTB again
 * (about 340 us later, in servo_begin), and a pulse cut in its last 340 us would come out up to
 * 340 us too long. The servo pins are driven low here, at the reset's cycle, instead. */
void mpsim_reset(mpsim_t *s) {
  avr_reset(s->avr);
  s->xon = 0;
  for (uint8_t p = 0; p < MPSIM_PINS; ++p) avr_raise_irq(s->pin_irq[p], 0);
}

/* A reset whose cause the firmware reads from MCUSR: bit 0 power-on, 1 external, 2 brown-out,
 * 3 watchdog (avr_reset clears the I/O registers, MCUSR included). */
void mpsim_reset_with_cause(mpsim_t *s, uint8_t cause) {
  mpsim_reset(s);
  if (cause & 0x01) avr_regbit_set(s->avr, s->avr->reset_flags.porf);
  if (cause & 0x02) avr_regbit_set(s->avr, s->avr->reset_flags.extrf);
  if (cause & 0x04) avr_regbit_set(s->avr, s->avr->reset_flags.borf);
  if (cause & 0x08) avr_regbit_set(s->avr, s->avr->reset_flags.wdrf);
}

/* Read or write EEPROM bytes (they survive resets, as on the chip). Returns 0 on success. */
int mpsim_eeprom(mpsim_t *s, uint32_t offset, uint8_t *data, uint32_t size, int write) {
  avr_eeprom_desc_t d;
  d.ee = data;
  d.offset = offset;
  d.size = size;
  return avr_ioctl(s->avr, write ? AVR_IOCTL_EEPROM_SET : AVR_IOCTL_EEPROM_GET, &d);
}

size_t mpsim_uart_write(mpsim_t *s, const uint8_t *data, size_t n) {
  size_t k = 0;
  while (k < n && s->in_len < IN_CAP) {
    s->in_buf[(s->in_head + s->in_len) % IN_CAP] = data[k++];
    s->in_len++;
  }
  pump(s);
  return k;
}

size_t mpsim_uart_pending(const mpsim_t *s) { return s->in_len; }
uint64_t mpsim_uart_last_input_cycle(const mpsim_t *s) { return s->last_input_cycle; }
void mpsim_uart_drop_pending(mpsim_t *s) { s->in_len = 0; }

size_t mpsim_uart_read(mpsim_t *s, uint8_t *bytes, uint64_t *cycles, size_t max) {
  size_t k = 0;
  while (k < max && s->out_len > 0) {
    bytes[k] = s->out_byte[s->out_head];
    cycles[k] = s->out_cycle[s->out_head];
    s->out_head = (s->out_head + 1) % OUT_CAP;
    s->out_len--;
    k++;
  }
  return k;
}

size_t mpsim_edges(mpsim_t *s, uint64_t *cycles, uint8_t *pins, uint8_t *levels, size_t max) {
  size_t k = 0;
  while (k < max && s->edge_len > 0) {
    const edge_t *e = &s->edges[s->edge_head];
    cycles[k] = e->cycle;
    pins[k] = e->pin;
    levels[k] = e->level;
    s->edge_head = (s->edge_head + 1) % EDGE_CAP;
    s->edge_len--;
    k++;
  }
  return k;
}

uint64_t mpsim_lost(const mpsim_t *s) { return s->out_lost + s->edge_lost; }
