// hal_host: the host (native test) side of hal.h. A simulated microsecond clock that advances a
// little on every read (so polling loops make progress), pins that log every write, a sonar
// model behind the two muxes, a Serial1 with hooks, and an EEPROM that can be told to fail.
#pragma once
#ifndef __AVR__
#include <stdint.h>
#include <deque>
#include <functional>
#include <vector>
#include "hal.h"

struct HalHostWrite {
  HalSignal signal;
  bool level;
  uint64_t at_us;
};

struct HalHostSonar {     // one HC-SR04 on a mux channel, relative to its trigger's falling edge
  bool present = true;    // false: the echo never rises
  bool stuck = false;     // echo held high all the time
  uint32_t rise_us = 300; // trigger end to echo rise
  uint32_t width_us = 0;  // echo width
};

struct HalHost {
  uint64_t now_us = 0;
  uint32_t poll_step_us = 1;           // time spent by each clock or pin read
  bool level[HAL_SIGNAL_COUNT] = {};
  std::vector<HalHostWrite> writes;
  HalHostSonar sonar[4];
  int fired_channel = -1;              // sensor triggered last
  uint64_t fired_at_us = 0;            // its trigger's falling edge
  uint32_t triggers = 0;
  uint64_t trig_rise_us = 0;
  uint32_t shortest_trigger_us = 0xFFFFFFFFu;
  bool capture_rising = true;
  uint64_t capture_armed_us = 0;
  std::deque<uint8_t> uart_rx;
  std::vector<uint8_t> uart_tx;
  std::function<void(const uint8_t *, uint16_t)> on_uart_tx;  // the peer sees what the MCU sends
  std::function<void()> on_advance;    // runs after every clock step (scheduled peer events)
  uint8_t eeprom[1024];
  bool eeprom_fails = false;
  uint8_t reset_flags = HAL_RESET_POWER;
  uint32_t wdt_pets = 0;
};

extern HalHost hal_host;
void hal_host_reset(void);            // fresh state, clock at 0
void hal_host_advance(uint64_t us);   // move the clock (runs on_advance)
int hal_host_channel(void);           // mux channel from the select lines
bool hal_host_echo_at(uint64_t t_us); // what the echo input shows at time t
#endif
