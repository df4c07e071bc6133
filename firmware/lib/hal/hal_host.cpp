// hal_host: see hal_host.h.
#ifndef __AVR__
#include "hal_host.h"
#include <string.h>
#include <new>

HalHost hal_host;

void hal_host_reset(void) {
  hal_host.~HalHost();
  new (&hal_host) HalHost();
  memset(hal_host.eeprom, 0xFF, sizeof hal_host.eeprom);
  hal_host.level[HAL_TRIG_INH] = true;
  hal_host.level[HAL_ECHO_INH] = true;
}

void hal_host_advance(uint64_t us) {
  if (!hal_host.on_advance) {
    hal_host.now_us += us;
    return;
  }
  // Step in small pieces so a peer scheduled on the clock sees every moment.
  while (us) {
    uint64_t step = us > 50 ? 50 : us;
    hal_host.now_us += step;
    us -= step;
    if (hal_host.on_advance) hal_host.on_advance();
  }
}

int hal_host_channel(void) {
  return (hal_host.level[HAL_SEL_A] ? 1 : 0) | (hal_host.level[HAL_SEL_B] ? 2 : 0);
}

// The echo of sensor ch seen through the echo mux (inhibited mux: the input reads low).
static bool sensor_echo(int ch, uint64_t t) {
  const HalHostSonar &s = hal_host.sonar[ch];
  if (s.stuck) return true;
  if (!s.present || ch != hal_host.fired_channel) return false;
  uint64_t rise = hal_host.fired_at_us + s.rise_us;
  return t >= rise && t < rise + s.width_us;
}

bool hal_host_echo_at(uint64_t t) {
  if (hal_host.level[HAL_ECHO_INH]) return false;
  return sensor_echo(hal_host_channel(), t);
}

void hal_init(void) {
  hal_write(HAL_TRIG_INH, true);
  hal_write(HAL_ECHO_INH, true);
  hal_write(HAL_SEL_A, false);
  hal_write(HAL_SEL_B, false);
  hal_write(HAL_TRIG, false);
}

uint32_t hal_millis(void) {
  hal_host_advance(hal_host.poll_step_us);
  return (uint32_t)(hal_host.now_us / 1000);
}

uint16_t hal_ticks(void) {
  hal_host_advance(hal_host.poll_step_us);
  return (uint16_t)(hal_host.now_us * HAL_TICKS_PER_US);
}

void hal_delay_us(uint16_t us) { hal_host_advance(us); }

void hal_wdt_pet(void) { hal_host.wdt_pets++; }

void hal_write(HalSignal s, bool high) {
  if (s >= HAL_SIGNAL_COUNT) return;
  if (s == HAL_TRIG && high && !hal_host.level[HAL_TRIG]) hal_host.trig_rise_us = hal_host.now_us;
  if (s == HAL_TRIG && !high && hal_host.level[HAL_TRIG]) {
    uint32_t width = (uint32_t)(hal_host.now_us - hal_host.trig_rise_us);
    if (width < hal_host.shortest_trigger_us) hal_host.shortest_trigger_us = width;
    hal_host.triggers++;
    if (!hal_host.level[HAL_TRIG_INH]) {  // the pulse reaches the selected sensor only
      hal_host.fired_channel = hal_host_channel();
      hal_host.fired_at_us = hal_host.now_us;
    }
  }
  hal_host.level[s] = high;
  hal_host.writes.push_back({s, high, hal_host.now_us});
}

bool hal_echo(void) {
  hal_host_advance(hal_host.poll_step_us);
  return hal_host_echo_at(hal_host.now_us);
}

void hal_capture_arm(bool rising) {
  hal_host.capture_rising = rising;
  hal_host.capture_armed_us = hal_host.now_us;
}

// Looks for the armed edge between arming and now; reports its time as Timer1 ticks.
bool hal_capture_get(uint16_t *ticks) {
  hal_host_advance(hal_host.poll_step_us);
  bool prev = hal_host_echo_at(hal_host.capture_armed_us);
  for (uint64_t t = hal_host.capture_armed_us + 1; t <= hal_host.now_us; t++) {
    bool cur = hal_host_echo_at(t);
    if (cur != prev && cur == hal_host.capture_rising) {
      *ticks = (uint16_t)(t * HAL_TICKS_PER_US);
      return true;
    }
    prev = cur;
  }
  hal_host.capture_armed_us = hal_host.now_us;
  return false;
}

void hal_uart_begin(uint32_t) { hal_host.uart_rx.clear(); }

int16_t hal_uart_read(void) {
  hal_host_advance(hal_host.poll_step_us);
  if (hal_host.uart_rx.empty()) return -1;
  uint8_t b = hal_host.uart_rx.front();
  hal_host.uart_rx.pop_front();
  return b;
}

void hal_uart_write(const uint8_t *buf, uint16_t len) {
  hal_host.uart_tx.insert(hal_host.uart_tx.end(), buf, buf + len);
  hal_host_advance((uint64_t)len * 40);  // 250 kbaud: 40 us per byte
  if (hal_host.on_uart_tx) hal_host.on_uart_tx(buf, len);
}

void hal_uart_put(uint8_t b) { hal_uart_write(&b, 1); }

void hal_uart_flush_rx(void) { hal_host.uart_rx.clear(); }

uint8_t hal_eeprom_read(uint16_t addr) { return hal_host.eeprom[addr % sizeof hal_host.eeprom]; }

bool hal_eeprom_write(uint16_t addr, uint8_t value) {
  if (hal_host.eeprom_fails) return false;
  hal_host.eeprom[addr % sizeof hal_host.eeprom] = value;
  return true;
}

uint8_t hal_reset_flags(void) { return hal_host.reset_flags; }

uint16_t hal_free_ram(void) { return 1000; }
#endif  // __AVR__
