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

// NOTE: the whole ISR in assembly (session 7: 370 -> about 190 B; the compiler's version saved 17
// registers). It does what the portable code describes: servo_pulse_ticks (2 ticks per us, kept
// TICKS_CEIL(SHORT) above MIN_US and TICKS_CEIL(LONG) below MAX_US) for the next pulse, and after the last
// pulse servo_frame (every position toward its target by at most SERVO_MAX_SPEED_US_PER_FRAME); the native
// tests check those C functions, the HIL tests (test_hil_usb, test_hil_gait) this code. The edge itself
// is the same as before: the spin loop takes 8 cycles, one Timer1 tick, so the edge lands 0..7 cycles after
// its tick, and the rising store comes 7 cycles after the falling one (rjmp 2, ld 2, or 1, st 2): a pulse
// is at most its ticks (servo.h).
extern volatile uint16_t servo_target[SERVO_COUNT];
extern const uint16_t servo_limits[SERVO_COUNT][2];
static_assert(HAL_TICKS_PER_US == 2, "the assembly doubles microseconds into ticks");
static_assert(sizeof(EdgeIo) == 4 && sizeof(st) == 5, "the assembly's offsets");
#define TICKS_CEIL(cycles) (((cycles) + SERVO_CYCLES_PER_TICK - 1) / SERVO_CYCLES_PER_TICK)
static_assert(TICKS_CEIL(SERVO_PULSE_SHORT_CYCLES) <= 63 && TICKS_CEIL(SERVO_PULSE_LONG_CYCLES) <= 63, "adiw/sbiw");
static_assert(LEAD_TICKS <= 63, "sbiw");

ISR(TIMER1_COMPA_vect, ISR_NAKED) {
  asm volatile(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "push r18\n\t"
      "push r19\n\t"
      "push r20\n\t"
      "push r21\n\t"
      "push r22\n\t"
      "push r26\n\t"
      "push r27\n\t"
      "push r30\n\t"
      "push r31\n\t"
      "ldi r30, lo8(%[st])\n\t"
      "ldi r31, hi8(%[st])\n\t"
      "ldd r24, Z+0\n\t"  // at = st.edge
      "ldd r25, Z+1\n\t"
      "ldd r20, Z+4\n\t"  // phase
      "mov r30, r20\n\t"
      "lsl r30\n\t"
      "lsl r30\n\t"
      "clr r31\n\t"
      "subi r30, lo8(-(%[io]))\n\t"
      "sbci r31, hi8(-(%[io]))\n\t"
      "lpm r26, Z+\n\t"  // X = the port that falls, r21 its AND mask, Z = the port that rises, r22 its OR mask
      "lpm r21, Z+\n\t"
      "lpm r18, Z+\n\t"
      "lpm r22, Z\n\t"
      "mov r30, r18\n\t"
      "clr r31\n\t"
      "clr r27\n\t"
      "1: lds r18, %[tcnt_l]\n\t"
      "lds r19, %[tcnt_h]\n\t"
      "sub r18, r24\n\t"
      "sbc r19, r25\n\t"
      "brmi 1b\n\t"
      "ld r18, X\n\t"
      "and r18, r21\n\t"
      "st X, r18\n\t"
      "rjmp .+0\n\t"
      "ld r18, Z\n\t"
      "or r18, r22\n\t"
      "st Z, r18\n\t"
      "cpi r20, %[count]\n\t"
      "brsh 3f\n\t"
      "mov r30, r20\n\t"
      "lsl r30\n\t"
      "clr r31\n\t"
      "subi r30, lo8(-(%[pos]))\n\t"
      "sbci r31, hi8(-(%[pos]))\n\t"
      "ld r18, Z\n\t"  // t = 2 * servo_pos[phase]
      "ldd r19, Z+1\n\t"
      "lsl r18\n\t"
      "rol r19\n\t"
      "mov r30, r20\n\t"
      "lsl r30\n\t"
      "lsl r30\n\t"
      "clr r31\n\t"
      "subi r30, lo8(-(%[lim]))\n\t"
      "sbci r31, hi8(-(%[lim]))\n\t"
      "lpm r26, Z+\n\t"  // at least 2 * MIN_US + short
      "lpm r27, Z+\n\t"
      "lsl r26\n\t"
      "rol r27\n\t"
      "adiw r26, %[lo_add]\n\t"
      "cp r18, r26\n\t"
      "cpc r19, r27\n\t"
      "brsh 2f\n\t"
      "movw r18, r26\n\t"
      "2: lpm r26, Z+\n\t"  // at most 2 * MAX_US - long
      "lpm r27, Z\n\t"
      "lsl r26\n\t"
      "rol r27\n\t"
      ".if %[hi_sub]\n\tsbiw r26, %[hi_sub]\n\t.endif\n\t"
      "cp r26, r18\n\t"
      "cpc r27, r19\n\t"
      "brsh 2f\n\t"
      "movw r18, r26\n\t"
      "2: add r24, r18\n\t"  // next = at + t
      "adc r25, r19\n\t"
      "inc r20\n\t"
      "rjmp 4f\n\t"
      "3: ldi r30, lo8(%[pos])\n\t"  // after the last pulse, in the idle gap: the ramp
      "ldi r31, hi8(%[pos])\n\t"
      "ldi r26, lo8(%[tgt])\n\t"
      "ldi r27, hi8(%[tgt])\n\t"
      "5: ld r18, Z\n\t"  // p
      "ldd r19, Z+1\n\t"
      "ld r24, X+\n\t"  // d = target - p
      "ld r25, X+\n\t"
      "sub r24, r18\n\t"
      "sbc r25, r19\n\t"
      "cpi r24, lo8(%[spd]+1)\n\t"
      "ldi r21, hi8(%[spd]+1)\n\t"
      "cpc r25, r21\n\t"
      "brlt 6f\n\t"
      "ldi r24, lo8(%[spd])\n\t"
      "ldi r25, hi8(%[spd])\n\t"
      "6: cpi r24, lo8(-%[spd])\n\t"
      "ldi r21, hi8(-%[spd])\n\t"
      "cpc r25, r21\n\t"
      "brge 7f\n\t"
      "ldi r24, lo8(-%[spd])\n\t"
      "ldi r25, hi8(-%[spd])\n\t"
      "7: add r18, r24\n\t"
      "adc r19, r25\n\t"
      "st Z+, r18\n\t"
      "st Z+, r19\n\t"
      "dec r20\n\t"  // phase counts down to 0: the next frame
      "brne 5b\n\t"
      "4: ldi r30, lo8(%[st])\n\t"
      "ldi r31, hi8(%[st])\n\t"
      "std Z+4, r20\n\t"
      "tst r20\n\t"
      "brne 8f\n\t"
      "ldd r24, Z+2\n\t"  // a new frame: next = frame_start += one frame
      "ldd r25, Z+3\n\t"
      "subi r24, lo8(-(%[frame]))\n\t"
      "sbci r25, hi8(-(%[frame]))\n\t"
      "std Z+3, r25\n\t"
      "std Z+2, r24\n\t"
      "8: std Z+1, r25\n\t"
      "std Z+0, r24\n\t"
      "sbiw r24, %[lead]\n\t"
      "sts %[ocr_h], r25\n\t"  // high byte first (TEMP)
      "sts %[ocr_l], r24\n\t"
      "pop r31\n\t"
      "pop r30\n\t"
      "pop r27\n\t"
      "pop r26\n\t"
      "pop r22\n\t"
      "pop r21\n\t"
      "pop r20\n\t"
      "pop r19\n\t"
      "pop r18\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "reti\n\t"
      :
      : [st] "i"(&st), [io] "i"(edge_io), [pos] "i"(servo_pos), [tgt] "i"(servo_target),
        [lim] "i"(servo_limits), [count] "n"(SERVO_COUNT), [lo_add] "n"(TICKS_CEIL(SERVO_PULSE_SHORT_CYCLES)),
        [hi_sub] "n"(TICKS_CEIL(SERVO_PULSE_LONG_CYCLES)), [spd] "n"(SERVO_MAX_SPEED_US_PER_FRAME),
        [frame] "n"((uint16_t)(SERVO_FRAME_US * (uint32_t)HAL_TICKS_PER_US)), [lead] "n"(LEAD_TICKS),
        [tcnt_l] "n"(_SFR_MEM_ADDR(TCNT1L)), [tcnt_h] "n"(_SFR_MEM_ADDR(TCNT1H)),
        [ocr_l] "n"(_SFR_MEM_ADDR(OCR1AL)), [ocr_h] "n"(_SFR_MEM_ADDR(OCR1AH)));
}
#endif  // __AVR__
