// gait: see gait.h and docs/protocol.md ("The gait").
#include "gait.h"
#include <stddef.h>
#include "hal.h"
#include "servo.h"

// The gait's state, one struct (its fields are reached from one address: less flash than separate variables).
static struct {
  GaitMove move;
  GaitResult result;
  uint32_t start_ms;
  uint8_t step;      // next step to apply
  bool running;
} g_;

// Targets per step and servo (big foot, height, front, back) in half-percent (0..200 = 0..100 %),
// or one of the codes below for the MOVE's own values; KEEP leaves a servo alone. NOTE: a code is FIELD + the
// index of its field in GaitMove: the three feet (100 + m/2 % in half-percent) come before the two heights (2 h).
enum { FIELD = 250, BIG = FIELD, FRONT, BACK, LO, HI, KEEP };
static_assert(offsetof(GaitMove, big_foot) == BIG - FIELD && offsetof(GaitMove, front_foot) == FRONT - FIELD &&
                  offsetof(GaitMove, back_foot) == BACK - FIELD && offsetof(GaitMove, min_height) == LO - FIELD &&
                  offsetof(GaitMove, max_height) == HI - FIELD,
              "gait: the step codes follow GaitMove's fields");
static const uint8_t steps[GAIT_STEPS][4] PROGMEM = {
    {KEEP, 0, KEEP, KEEP},     // 0: the big foot carries the body
    {KEEP, KEEP, 100, 100},    // 1: small feet (in the air) to 50 %
    {KEEP, 200, KEEP, KEEP},   // 2: the small feet carry the body
    {100, KEEP, KEEP, KEEP},   // 3: big foot (in the air) to 50 %
    {KEEP, 0, KEEP, KEEP},     // 4: big foot down again
    {KEEP, LO, KEEP, KEEP},    // 5: height to MinHeight
    {BIG, KEEP, KEEP, KEEP},   // 6: big foot to 50 + b/2 %
    {KEEP, HI, KEEP, KEEP},    // 7: height to MaxHeight
    {KEEP, KEEP, FRONT, BACK}  // 8: front and back feet together
};

static void apply(uint8_t step) {
  auto *g = &g_;
  for (uint8_t i = 0; i < 4; i++) {
    uint8_t v = pgm_read_byte(&steps[step][i]);
    if (v == KEEP) continue;
    if (v >= FIELD) {
      uint8_t f = (uint8_t)(v - FIELD), x = ((const uint8_t *)&g->move)[f];
      v = f < LO - FIELD ? (uint8_t)(100 + (int8_t)x) : (uint8_t)(2 * x);
    }
    servo_set_target(i, servo_half_pct_to_us(i, v));
  }
}

void gait_start(const GaitMove *move, uint32_t now_ms) {
  auto *g = &g_;
  g->move = *move;
  g->result.asked = move->count;
  g->result.done = 0;
  g->result.ms = 0;
  g->result.stopped = false;
  g->start_ms = now_ms;
  g->step = 0;
  g->running = true;
  gait_poll(now_ms);
}

// NOTE: out of line, shared by the end and the stop (each inlined 32-bit subtraction costs about 40 B).
static void __attribute__((noinline)) finish(uint32_t now_ms, bool stopped) {
  auto *g = &g_;
  g->running = false;
  g->result.stopped = stopped;
  g->result.ms = now_ms - g->start_ms;
}

// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
__attribute__((noinline)) bool gait_poll(uint32_t now_ms) {
  auto *g = &g_;
  if (!g->running) return false;
  // A step whose servos are already there takes no time: several may pass in one call.
  for (uint8_t guard = 0; guard <= GAIT_STEPS && servo_reached(); guard++) {
    if (g->step == GAIT_STEPS) {
      g->step = 0;
      if (++g->result.done >= g->move.count) {
        finish(now_ms, false);
        return true;
      }
    }
    apply(g->step++);
  }
  return false;
}

bool gait_stop(uint32_t now_ms) {
  servo_hold();
  if (!g_.running) return false;
  finish(now_ms, true);
  return true;
}

bool gait_running(void) { return g_.running; }
const GaitResult *gait_result(void) { return &g_.result; }
