// gait: see gait.h and docs/protocol.md ("The gait").
#include "gait.h"
#include "hal.h"
#include "servo.h"

static GaitMove move_;
static GaitResult result_;
static uint32_t start_ms;
static uint8_t step_;      // next step to apply
static bool running;

// Targets per step and servo (big foot, height, front, back) in half-percent (0..200 = 0..100 %),
// or one of the codes below for the MOVE's own values; KEEP leaves a servo alone.
enum { KEEP = 255, LO = 254, HI = 253, BIG = 252, FRONT = 251, BACK = 250 };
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
  for (uint8_t i = 0; i < 4; i++) {
    uint8_t v = pgm_read_byte(&steps[step][i]);
    if (v == KEEP) continue;
    if (v == LO) v = (uint8_t)(2 * move_.min_height);
    else if (v == HI) v = (uint8_t)(2 * move_.max_height);
    else if (v == BIG) v = (uint8_t)(100 + move_.big_foot);
    else if (v == FRONT) v = (uint8_t)(100 + move_.front_foot);
    else if (v == BACK) v = (uint8_t)(100 + move_.back_foot);
    servo_set_target(i, servo_half_pct_to_us(i, v));
  }
}

void gait_start(const GaitMove *move, uint32_t now_ms) {
  move_ = *move;
  result_.asked = move->count;
  result_.done = 0;
  result_.ms = 0;
  result_.stopped = false;
  start_ms = now_ms;
  step_ = 0;
  running = true;
  gait_poll(now_ms);
}

// NOTE: out of line, shared by the end and the stop (each inlined 32-bit subtraction costs about 40 B).
static void __attribute__((noinline)) finish(uint32_t now_ms, bool stopped) {
  running = false;
  result_.stopped = stopped;
  result_.ms = now_ms - start_ms;
}

// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
__attribute__((noinline)) bool gait_poll(uint32_t now_ms) {
  if (!running) return false;
  // A step whose servos are already there takes no time: several may pass in one call.
  for (uint8_t guard = 0; guard <= GAIT_STEPS && servo_reached(); guard++) {
    if (step_ == GAIT_STEPS) {
      step_ = 0;
      if (++result_.done >= move_.count) {
        finish(now_ms, false);
        return true;
      }
    }
    apply(step_++);
  }
  return false;
}

bool gait_stop(uint32_t now_ms) {
  servo_hold();
  if (!running) return false;
  finish(now_ms, true);
  return true;
}

bool gait_running(void) { return running; }
const GaitResult *gait_result(void) { return &result_; }
