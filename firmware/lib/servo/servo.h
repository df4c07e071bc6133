// servo: 4 servo pulses in a 50 Hz frame, made by the Timer1 compare-A ISR (servo_isr_avr.cpp).
// The ramp lives on the ISR side too: once per frame every position moves toward its target by at
// most SERVO_MAX_SPEED_US_PER_FRAME, so a blocking transfer in the main loop never stalls motion.
#pragma once
#include <stdint.h>
#include <stdbool.h>

#define SERVO_BIG_FOOT 0  // forward/back
#define SERVO_HEIGHT 1    // big foot up/down
#define SERVO_FRONT 2
#define SERVO_BACK 3

void servo_init(void);                          // all at centre (with trim), pulses start
void servo_set_target(uint8_t i, uint16_t us);  // clamped to the servo's limits
uint16_t servo_target_us(uint8_t i);
uint16_t servo_pos_us(uint8_t i);               // the pulse sent in the current frame
bool servo_reached(void);                       // every position equals its target
void servo_hold(void);                          // targets := positions (STOP)
void servo_frame(void);                         // one frame of the ramp (the ISR calls it)
uint32_t servo_frames(void);                    // frames since start

uint16_t servo_min_us(uint8_t i);
uint16_t servo_max_us(uint8_t i);
uint16_t servo_centre_us(uint8_t i);
// Position in half-percent (0..200 = 0..100 %) -> pulse: piecewise linear through
// 0 % = one end, 50 % = trimmed centre, 100 % = the other end; direction picks the end.
uint16_t servo_half_pct_to_us(uint8_t i, uint8_t half_pct);
