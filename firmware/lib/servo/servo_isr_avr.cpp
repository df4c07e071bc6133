// servo_isr_avr: the pulse train. Timer1 runs free at 0.5 us; compare A fires SERVO_ISR_LEAD_US
// before each edge and the ISR spins to the exact tick, so other interrupts shorter than the lead
// add no jitter. Pulses follow each other: servo i falls in the same instant servo i+1 rises.
#ifdef __AVR__
#include <avr/interrupt.h>
#include "config.h"
#include "hal.h"
#include "hal_avr_pins.h"
#include "servo.h"

extern volatile uint16_t servo_pos[SERVO_COUNT];
// The pulse train's state, one struct (its fields are reached from one address: less flash).
static struct {
  uint16_t edge;         // tick of the next edge
  uint16_t frame_start;  // tick of the current frame's first edge
  uint8_t phase;         // next edge: 0 = rise of servo 0 .. 4 = fall of servo 3
} st;

#define LEAD_TICKS (SERVO_ISR_LEAD_US * HAL_TICKS_PER_US)

void servo_isr_start(void) {
  HAL_CLR(SERVO0_PIN); HAL_OUTPUT(SERVO0_PIN);
  HAL_CLR(SERVO1_PIN); HAL_OUTPUT(SERVO1_PIN);
  HAL_CLR(SERVO2_PIN); HAL_OUTPUT(SERVO2_PIN);
  HAL_CLR(SERVO3_PIN); HAL_OUTPUT(SERVO3_PIN);
  HAL_ATOMIC {
    st.phase = 0;
    st.frame_start = st.edge = (uint16_t)(TCNT1 + 200);
    OCR1A = (uint16_t)(st.edge - LEAD_TICKS);
    TIFR1 = _BV(OCF1A);
    TIMSK1 |= _BV(OCIE1A);
  }
}

// Per phase: the pin that falls and the pin that rises (data-space port address, mask). Phase 0 clears
// nothing (AND 0xFF), phase 4 sets nothing (OR 0): every edge runs the same instructions, so the
// delay from the tick to the pin is the same for the rise and the fall of a pulse (see servo.h).
struct EdgeIo {
  uint8_t clr_port, clr_mask, set_port, set_mask;
};
#define EDGE(fall, rise) \
  { HAL_PORT_ADDR(fall), (uint8_t)~HAL_MASK_OF(fall), HAL_PORT_ADDR(rise), HAL_MASK_OF(rise) }
static const EdgeIo edge_io[SERVO_COUNT + 1] PROGMEM = {
    {HAL_PORT_ADDR(SERVO3_PIN), 0xFF, HAL_PORT_ADDR(SERVO0_PIN), HAL_MASK_OF(SERVO0_PIN)},
    EDGE(SERVO0_PIN, SERVO1_PIN),
    EDGE(SERVO1_PIN, SERVO2_PIN),
    EDGE(SERVO2_PIN, SERVO3_PIN),
    {HAL_PORT_ADDR(SERVO3_PIN), (uint8_t)~HAL_MASK_OF(SERVO3_PIN), HAL_PORT_ADDR(SERVO3_PIN), 0}};

ISR(TIMER1_COMPA_vect) {
  auto *g = &st;
  const uint16_t at = g->edge;
  const uint8_t phase = g->phase;
  union {
    uint32_t raw;
    EdgeIo e;
  } io;
  io.raw = pgm_read_dword(&edge_io[phase]);  // one lpm Z+ run
  volatile uint8_t *clr = (volatile uint8_t *)(uint16_t)io.e.clr_port;
  volatile uint8_t *set = (volatile uint8_t *)(uint16_t)io.e.set_port;
  // NOTE: in assembly so the timing in servo.h holds whatever the compiler does: the spin loop takes
  // 8 cycles, one Timer1 tick, so the edge lands 0..7 cycles after its tick, and the rising store
  // comes 7 cycles after the falling one (rjmp 2, ld 2, or 1, st 2): a pulse is at most its ticks (servo.h).
  uint16_t t;
  asm volatile(
      "1: lds %A[t], %[tcnt_l]\n\t"
      "lds %B[t], %[tcnt_h]\n\t"
      "sub %A[t], %A[at]\n\t"
      "sbc %B[t], %B[at]\n\t"
      "brmi 1b\n\t"
      "ld __tmp_reg__, %a[clr]\n\t"
      "and __tmp_reg__, %[clr_mask]\n\t"
      "st %a[clr], __tmp_reg__\n\t"
      "rjmp .+0\n\t"
      "ld __tmp_reg__, %a[set]\n\t"
      "or __tmp_reg__, %[set_mask]\n\t"
      "st %a[set], __tmp_reg__\n\t"
      : [t] "=&r"(t)
      : [at] "r"(at), [clr] "e"(clr), [set] "e"(set), [clr_mask] "r"(io.e.clr_mask),
        [set_mask] "r"(io.e.set_mask), [tcnt_l] "n"(_SFR_MEM_ADDR(TCNT1L)), [tcnt_h] "n"(_SFR_MEM_ADDR(TCNT1H))
      : "memory");
  uint16_t next;
  if (phase < SERVO_COUNT) {
    next = (uint16_t)(at + servo_pulse_ticks(phase, servo_pos[phase]));
    g->phase = (uint8_t)(phase + 1);
  } else {
    servo_frame();  // NOTE: in the idle gap, after the last pulse: widths never change mid-pulse
    next = g->frame_start = (uint16_t)(g->frame_start + (uint16_t)(SERVO_FRAME_US * (uint32_t)HAL_TICKS_PER_US));
    g->phase = 0;
  }
  g->edge = next;
  OCR1A = (uint16_t)(next - LEAD_TICKS);
}
#endif  // __AVR__
