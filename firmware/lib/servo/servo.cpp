// servo: the portable part (limits, mapping, ramp); see servo.h.
#include "servo.h"
#include "config.h"
#include "hal.h"
#include <string.h>

// Not static: the ISR's assembly reads the limits and the targets (servo_isr_avr.cpp).
extern const uint16_t servo_limits[SERVO_COUNT][2];
const uint16_t servo_limits[SERVO_COUNT][2] PROGMEM = {
    {SERVO0_MIN_US, SERVO0_MAX_US},
    {SERVO1_MIN_US, SERVO1_MAX_US},
    {SERVO2_MIN_US, SERVO2_MAX_US},
    {SERVO3_MIN_US, SERVO3_MAX_US}};
// The trimmed centre of each servo: (min + max) / 2 + trim, worked out by the compiler.
#define CENTRE(n) (uint16_t)((SERVO##n##_MIN_US + SERVO##n##_MAX_US) / 2 + SERVO##n##_TRIM_US)
static const uint16_t servo_centre[SERVO_COUNT] PROGMEM = {CENTRE(0), CENTRE(1), CENTRE(2), CENTRE(3)};
static const int8_t servo_dir[SERVO_COUNT] PROGMEM = {SERVO0_DIR, SERVO1_DIR, SERVO2_DIR, SERVO3_DIR};

// Shared with the ISR: 16-bit values, read and written in atomic blocks from the main loop.
volatile uint16_t servo_pos[SERVO_COUNT];
volatile uint16_t servo_target[SERVO_COUNT];

uint16_t servo_min_us(uint8_t i) { return pgm_read_word(&servo_limits[i][0]); }
uint16_t servo_max_us(uint8_t i) { return pgm_read_word(&servo_limits[i][1]); }
uint16_t servo_centre_us(uint8_t i) { return pgm_read_word(&servo_centre[i]); }

// Rounded x / 100 for x <= 250000 by multiply and shift (no division on the AVR).
static uint16_t div100(uint32_t x) { return (uint16_t)(((x + 50) * 10486UL) >> 20); }

uint16_t servo_half_pct_to_us(uint8_t i, uint8_t half_pct) {
  if (half_pct > 200) half_pct = 200;
  if ((int8_t)pgm_read_byte(&servo_dir[i]) < 0) half_pct = (uint8_t)(200 - half_pct);
  uint16_t base = servo_min_us(i), c = servo_centre_us(i), span = (uint16_t)(c - base);
  if (half_pct > 100) {  // NOTE: one multiply for both halves (each inlined copy costs flash)
    base = c;
    span = (uint16_t)(servo_max_us(i) - c);
    half_pct = (uint8_t)(half_pct - 100);
  }
  return (uint16_t)(base + div100((uint32_t)span * half_pct));
}

#define TICKS_CEIL(cycles) (((cycles) + SERVO_CYCLES_PER_TICK - 1) / SERVO_CYCLES_PER_TICK)

uint16_t servo_pulse_ticks(uint8_t i, uint16_t us) {
  uint16_t t = (uint16_t)(us * HAL_TICKS_PER_US);
  uint16_t lo = (uint16_t)(servo_min_us(i) * HAL_TICKS_PER_US + TICKS_CEIL(SERVO_PULSE_SHORT_CYCLES));
  uint16_t hi = (uint16_t)(servo_max_us(i) * HAL_TICKS_PER_US - TICKS_CEIL(SERVO_PULSE_LONG_CYCLES));
  return t < lo ? lo : t > hi ? hi : t;
}

// NOTE: out of line: inlined by LTO it made the firmware larger (a noinline sweep, docs/firmware.md).
__attribute__((noinline)) void servo_set_target(uint8_t i, uint16_t us) {
  if (i >= SERVO_COUNT) return;
  if (us < servo_min_us(i)) us = servo_min_us(i);
  if (us > servo_max_us(i)) us = servo_max_us(i);
  HAL_ATOMIC { servo_target[i] = us; }
}

uint16_t servo_target_us(uint8_t i) {
  uint16_t v = 0;
  if (i < SERVO_COUNT) HAL_ATOMIC { v = servo_target[i]; }
  return v;
}

uint16_t servo_pos_us(uint8_t i) {
  uint16_t v = 0;
  if (i < SERVO_COUNT) HAL_ATOMIC { v = servo_pos[i]; }
  return v;
}

bool servo_reached(void) {
  bool all = true;
  HAL_ATOMIC { all = memcmp((const void *)servo_pos, (const void *)servo_target, sizeof servo_target) == 0; }
  return all;
}

void servo_hold(void) {
  // NOTE: one block copy (the ISR is held off meanwhile), shorter than the element loop on volatile words.
  HAL_ATOMIC { memcpy((void *)servo_target, (const void *)servo_pos, sizeof servo_target); }
}

void servo_frame(void) {
  // NOTE: the step as one signed difference, clamped (positions and targets lie within 500..2500 us).
  for (uint8_t i = 0; i < SERVO_COUNT; i++) {
    uint16_t p = servo_pos[i];
    int16_t d = (int16_t)(servo_target[i] - p);
    if (d > SERVO_MAX_SPEED_US_PER_FRAME) d = SERVO_MAX_SPEED_US_PER_FRAME;
    else if (d < -SERVO_MAX_SPEED_US_PER_FRAME) d = -SERVO_MAX_SPEED_US_PER_FRAME;
    servo_pos[i] = (uint16_t)(p + d);
  }
}

void servo_isr_start(void);  // servo_isr_avr.cpp; nothing to start on the host

void servo_init(void) {
  HAL_ATOMIC {
    for (uint8_t i = 0; i < SERVO_COUNT; i++) servo_pos[i] = servo_target[i] = servo_centre_us(i);
  }
#ifdef __AVR__
  servo_isr_start();
#endif
}
