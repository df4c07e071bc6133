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
static uint8_t phase;        // next edge: 0 = rise of servo 0 .. 4 = fall of servo 3
static uint16_t edge;        // tick of the next edge
static uint16_t frame_start; // tick of the current frame's first edge

#define LEAD_TICKS (SERVO_ISR_LEAD_US * HAL_TICKS_PER_US)

void servo_isr_start(void) {
  HAL_CLR(SERVO0_PIN); HAL_OUTPUT(SERVO0_PIN);
  HAL_CLR(SERVO1_PIN); HAL_OUTPUT(SERVO1_PIN);
  HAL_CLR(SERVO2_PIN); HAL_OUTPUT(SERVO2_PIN);
  HAL_CLR(SERVO3_PIN); HAL_OUTPUT(SERVO3_PIN);
  HAL_ATOMIC {
    phase = 0;
    frame_start = edge = (uint16_t)(TCNT1 + 200);
    OCR1A = (uint16_t)(edge - LEAD_TICKS);
    TIFR1 = _BV(OCF1A);
    TIMSK1 |= _BV(OCIE1A);
  }
}

ISR(TIMER1_COMPA_vect) {
  const uint16_t at = edge;
  while ((int16_t)(TCNT1 - at) < 0) {
  }
  switch (phase) {
    case 0: HAL_SET(SERVO0_PIN); break;
    case 1: HAL_CLR(SERVO0_PIN); HAL_SET(SERVO1_PIN); break;
    case 2: HAL_CLR(SERVO1_PIN); HAL_SET(SERVO2_PIN); break;
    case 3: HAL_CLR(SERVO2_PIN); HAL_SET(SERVO3_PIN); break;
    default: HAL_CLR(SERVO3_PIN); break;
  }
  if (phase < SERVO_COUNT) {
    edge = (uint16_t)(at + servo_pos[phase] * HAL_TICKS_PER_US);
    phase++;
  } else {
    servo_frame();  // NOTE: in the idle gap, after the last pulse: widths never change mid-pulse
    frame_start = (uint16_t)(frame_start + (uint16_t)(SERVO_FRAME_US * (uint32_t)HAL_TICKS_PER_US));
    edge = frame_start;
    phase = 0;
  }
  OCR1A = (uint16_t)(edge - LEAD_TICKS);
}
#endif  // __AVR__
