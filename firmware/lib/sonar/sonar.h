// sonar: one HC-SR04 ping through the muxes, timed by Timer1 input capture (0.5 us).
#pragma once
#include <stdint.h>

#define SONAR_NO_ECHO (-1)  // nothing within range, or nothing wired
#define SONAR_STUCK (-2)    // echo already high before the trigger

int16_t sonar_ping(uint8_t sensor);             // mm, SONAR_NO_ECHO or SONAR_STUCK; waits out the ping gap
uint16_t sonar_ticks_to_mm(uint16_t ticks);     // echo width in Timer1 ticks -> distance in mm
bool sonar_ready(void);                         // the ping gap since the last ping has passed
void sonar_reset(void);                         // forget the last ping time (start-up)
