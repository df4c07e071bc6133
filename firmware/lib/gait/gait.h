// gait: the MOVE sequence as a non-blocking state machine. It only sets servo targets and
// waits until they are reached (the servo ISR ramps), so the main loop keeps serving the link.
#pragma once
#include <stdint.h>
#include <stdbool.h>

struct GaitMove {
  int8_t big_foot, front_foot, back_foot;  // -100..100, relative to the 50 % rest
  uint8_t min_height, max_height;          // 0..100 %
  uint8_t count;                           // movements, 1..MOVE_MAX_COUNT
};

// NOTE: packed, in the order of the MOVE reply's fields: reply_move prints it as it is (reply.h).
struct __attribute__((packed)) GaitResult {
  uint8_t asked, done;
  uint32_t ms;
  bool stopped;
};

#define GAIT_STEPS 9  // per movement: 5 to normalise, then lower, big foot, raise, small feet

void gait_start(const GaitMove *move, uint32_t now_ms);
bool gait_poll(uint32_t now_ms);   // advances; true once when the gait has just finished
bool gait_stop(uint32_t now_ms);   // holds the pose at once; false when no gait ran
bool gait_running(void);
const GaitResult *gait_result(void);
