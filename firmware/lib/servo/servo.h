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
void servo_frame(void);                         // one frame of the ramp (the AVR's ISR does the same in assembly)

uint16_t servo_min_us(uint8_t i);
uint16_t servo_max_us(uint8_t i);
uint16_t servo_centre_us(uint8_t i);
// Position in half-percent (0..200 = 0..100 %) -> pulse: piecewise linear through
// 0 % = one end, 50 % = trimmed centre, 100 % = the other end; direction picks the end.
uint16_t servo_half_pct_to_us(uint8_t i, uint8_t half_pct);

// What the ISR really sends (servo_isr_avr.cpp, all assembly since session 7): every edge lands 0..7 CPU
// cycles after its Timer1 tick (an 8-cycle spin loop on an 8-cycle tick), and in one ISR the rising
// store comes 7 cycles after the falling one, so a pulse of n ticks lasts n * 8 cycles - 14 .. + 0: never
// longer than its ticks, whatever the main loop's instructions do to the ISR's entry (with 5 cycles it was
// -12 .. +2, and a change of the main loop could move a 1500 us pulse to 1500.06 us).
#define SERVO_CYCLES_PER_TICK 8      // F_CPU / Timer1 prescaler (16 MHz / 8)
#define SERVO_PULSE_SHORT_CYCLES 14  // worst case below the nominal width
#define SERVO_PULSE_LONG_CYCLES 0    // worst case above it
// Timer1 ticks for a pulse of us: 2 * us, kept inside the servo's limits by that worst case, so no
// pulse ever measures outside MIN_US..MAX_US (the rig once saw 2001 us on a 2000 us limit).
// The AVR's ISR does the same in assembly (servo_isr_avr.cpp): keep the two alike (native tests check this
// one, the HIL tests test_hil_usb/test_hil_gait the ISR's pulses).
uint16_t servo_pulse_ticks(uint8_t i, uint16_t us);
