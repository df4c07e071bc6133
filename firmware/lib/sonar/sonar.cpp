// sonar: see sonar.h.
#include "sonar.h"
#include "config.h"
#include "hal.h"
#include "mux.h"

#define RISE_TICKS ((uint16_t)(SONAR_RISE_TIMEOUT_US * (uint32_t)HAL_TICKS_PER_US))
#define ECHO_MAX_TICKS ((uint16_t)(SONAR_ECHO_MAX_US * (uint32_t)HAL_TICKS_PER_US))

static uint16_t last_ping_ms;  // 16-bit: after a 65 s pause a ping may at worst wait one gap more
static bool pinged;

void sonar_reset(void) { HAL_ZERO_AGAIN(pinged = false;) }

// mm = t_us * c / 2 = ticks * c / 4e6, as a multiply by a 16.16 constant (no division on the AVR);
// the constant's rounding error is below 0.01 %.
#define MM_PER_TICK_Q16 ((uint32_t)((SONAR_SPEED_OF_SOUND_MM_S * 65536ULL + 2000000ULL) / 4000000ULL))
uint16_t sonar_ticks_to_mm(uint16_t ticks) {
  return (uint16_t)(((uint32_t)ticks * MM_PER_TICK_Q16 + 32768UL) >> 16);
}

bool sonar_ready(void) {
  return !pinged || (uint16_t)((uint16_t)hal_millis() - last_ping_ms) >= SONAR_PING_GAP_MS;
}

// Waits for the armed edge for at most span ticks after start.
static bool wait_edge(uint16_t start, uint16_t span, uint16_t *at) {
  for (;;) {
    if (hal_capture_get(at)) return true;
    if ((uint16_t)(hal_ticks() - start) > span) return hal_capture_get(at);
  }
}

int16_t sonar_ping(uint8_t sensor) {
  while (!sonar_ready()) hal_wdt_pet();
  mux_enable(sensor);
  hal_delay_us(SONAR_MUX_SETTLE_US);
  int16_t result = SONAR_NO_ECHO;
  if (hal_echo()) {
    result = SONAR_STUCK;
  } else {
    hal_capture_arm(true);
    hal_write(HAL_TRIG, true);
    hal_delay_us(SONAR_TRIG_US);
    hal_write(HAL_TRIG, false);
    last_ping_ms = (uint16_t)hal_millis();
    pinged = true;
    uint16_t rise, fall;
    if (wait_edge(hal_ticks(), RISE_TICKS, &rise)) {
      hal_capture_arm(false);
      // NOTE: an echo that fell before the edge was re-armed would be lost; the shortest echo
      // (2 cm) lasts 116 us, far longer than this gap.
      if (wait_edge(rise, ECHO_MAX_TICKS, &fall)) {
        uint16_t width = (uint16_t)(fall - rise);
        if (width <= ECHO_MAX_TICKS) result = (int16_t)sonar_ticks_to_mm(width);
      }
    }
  }
  mux_disable();
  return result;
}
