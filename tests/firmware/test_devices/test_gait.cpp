// The MOVE sequence: order and targets of the servo moves, the ramp limit, STOP in the middle.
#include <gtest/gtest.h>
#include <cstdlib>
#include <vector>
#include "config.h"
#include "gait.h"
#include "hal_host.h"
#include "servo.h"

struct Move {
  int servo;
  uint16_t target;
};

// Runs frames until the gait ends (or max_frames), recording every target change and checking
// the ramp and that a step starts only once the previous one is reached.
struct Runner {
  std::vector<Move> moves;
  uint32_t now_ms = 0;
  uint32_t frames = 0;
  bool finished = false;

  void record_changes(uint16_t before[4]) {
    for (int i = 0; i < 4; i++)
      if (servo_target_us((uint8_t)i) != before[i]) moves.push_back({i, servo_target_us((uint8_t)i)});
  }
  void run(const GaitMove &m, uint32_t max_frames = 100000) {
    uint16_t before[4];
    for (int i = 0; i < 4; i++) before[i] = servo_target_us((uint8_t)i);
    gait_start(&m, now_ms);
    record_changes(before);
    step(max_frames);
  }
  void step(uint32_t n) {
    for (uint32_t f = 0; f < n && gait_running(); f++) {
      uint16_t pos[4];
      for (int i = 0; i < 4; i++) pos[i] = servo_pos_us((uint8_t)i);
      servo_frame();  // what the ISR does once per 20 ms frame
      now_ms += SERVO_FRAME_US / 1000;
      frames++;
      for (int i = 0; i < 4; i++) {
        int d = std::abs((int)servo_pos_us((uint8_t)i) - (int)pos[i]);
        ASSERT_LE(d, SERVO_MAX_SPEED_US_PER_FRAME) << "servo " << i << " jumped";
        ASSERT_GE(servo_pos_us((uint8_t)i), servo_min_us((uint8_t)i));
        ASSERT_LE(servo_pos_us((uint8_t)i), servo_max_us((uint8_t)i));
      }
      bool reached = servo_reached();
      uint16_t before[4];
      for (int i = 0; i < 4; i++) before[i] = servo_target_us((uint8_t)i);
      if (gait_poll(now_ms)) finished = true;
      for (int i = 0; i < 4; i++) {
        if (servo_target_us((uint8_t)i) != before[i]) {
          ASSERT_TRUE(reached) << "a step began before the previous one was reached";
        }
      }
      record_changes(before);
    }
  }
};

static uint16_t at(int servo, int half_pct) { return servo_half_pct_to_us((uint8_t)servo, (uint8_t)half_pct); }

class Gait : public ::testing::Test {
 protected:
  void SetUp() override {
    hal_host_reset();
    servo_init();
  }
};

TEST(ServoMap, PercentagesOntoTheCalibratedRange) {
  for (uint8_t i = 0; i < SERVO_COUNT; i++) {
    EXPECT_EQ(servo_half_pct_to_us(i, 0), servo_min_us(i));
    EXPECT_EQ(servo_half_pct_to_us(i, 100), servo_centre_us(i));
    EXPECT_EQ(servo_half_pct_to_us(i, 200), servo_max_us(i));
    EXPECT_EQ(servo_half_pct_to_us(i, 250), servo_max_us(i));  // clamped
    uint16_t prev = 0;
    for (int hp = 0; hp <= 200; hp++) {  // monotonic, at most 1 us off the exact line
      uint16_t us = servo_half_pct_to_us(i, (uint8_t)hp);
      EXPECT_GE(us, prev);
      prev = us;
      double c = servo_centre_us(i), lo = servo_min_us(i), hi = servo_max_us(i);
      double exact = hp <= 100 ? lo + (c - lo) * hp / 100.0 : c + (hi - c) * (hp - 100) / 100.0;
      EXPECT_NEAR(us, exact, 1.0);
    }
  }
}

TEST(ServoMap, TargetsAreClampedToTheLimits) {
  hal_host_reset();
  servo_init();
  servo_set_target(0, 100);
  EXPECT_EQ(servo_target_us(0), servo_min_us(0));
  servo_set_target(0, 9000);
  EXPECT_EQ(servo_target_us(0), servo_max_us(0));
  servo_set_target(9, 1500);  // no such servo: ignored
  EXPECT_EQ(servo_target_us(9), 0);
}

// The ISR's pulse is its ticks * 8 CPU cycles, minus up to SERVO_PULSE_SHORT_CYCLES or plus up to
// SERVO_PULSE_LONG_CYCLES (servo.h); even at those extremes every pulse stays inside the limits, and
// away from the limits the width is the commanded one.
TEST(ServoMap, PulsesStayInsideTheLimitsWhateverTheEdgeTiming) {
  for (uint8_t i = 0; i < SERVO_COUNT; i++) {
    const long lo_cycles = 16L * servo_min_us(i), hi_cycles = 16L * servo_max_us(i);
    for (uint16_t us = 0; us <= 3000; us++) {
      long cycles = (long)servo_pulse_ticks(i, us) * SERVO_CYCLES_PER_TICK;
      EXPECT_GE(cycles - SERVO_PULSE_SHORT_CYCLES, lo_cycles) << "servo " << int(i) << " at " << us << " us";
      EXPECT_LE(cycles + SERVO_PULSE_LONG_CYCLES, hi_cycles) << "servo " << int(i) << " at " << us << " us";
      if (us >= servo_min_us(i) + 1 && us <= servo_max_us(i) - 1) {
        EXPECT_EQ(servo_pulse_ticks(i, us), 2 * us);
      }
    }
    // The limits themselves: the top one exactly (a pulse is never longer than its ticks), two ticks (1 us)
    // inside at the bottom (a pulse may be up to 14 cycles short).
    EXPECT_EQ(servo_pulse_ticks(i, servo_max_us(i)), 2 * servo_max_us(i));
    EXPECT_EQ(servo_pulse_ticks(i, servo_min_us(i)), 2 * servo_min_us(i) + 2);
  }
}

TEST_F(Gait, OneMovementOrderAndTargets) {
  Runner r;
  r.run({-60, 0, 0, 0, 100, 1});
  ASSERT_TRUE(r.finished);
  // From the centre pose: height 0 %, (small feet already at 50 %), height 100 %, (big foot already
  // at 50 %), height 0 %, (MinHeight 0 % already), big foot 20 %, height 100 %, (small feet at 50 %).
  std::vector<std::pair<int, uint16_t>> want = {{SERVO_HEIGHT, at(1, 0)},   {SERVO_HEIGHT, at(1, 200)},
                                                {SERVO_HEIGHT, at(1, 0)},   {SERVO_BIG_FOOT, at(0, 40)},
                                                {SERVO_HEIGHT, at(1, 200)}};
  ASSERT_EQ(r.moves.size(), want.size());
  for (size_t i = 0; i < want.size(); i++) {
    EXPECT_EQ(r.moves[i].servo, want[i].first) << i;
    EXPECT_EQ(r.moves[i].target, want[i].second) << i;
  }
  const GaitResult *g = gait_result();
  EXPECT_EQ(g->asked, 1);
  EXPECT_EQ(g->done, 1);
  EXPECT_FALSE(g->stopped);
  // 500 + 1000 + 1000 + 300 + 1000 us of travel at 20 us per 20 ms frame
  uint32_t frames = (500 + 1000 + 1000 + 300 + 1000) / SERVO_MAX_SPEED_US_PER_FRAME;
  EXPECT_EQ(g->ms, frames * SERVO_FRAME_US / 1000);
}

TEST_F(Gait, SmallFeetMoveTogetherLast) {
  Runner r;
  r.run({0, 60, -60, 20, 80, 1});
  ASSERT_TRUE(r.finished);
  ASSERT_GE(r.moves.size(), 2u);
  Move a = r.moves[r.moves.size() - 2], b = r.moves.back();
  EXPECT_EQ(a.servo, SERVO_FRONT);
  EXPECT_EQ(a.target, at(2, 160));  // 50 + 60/2 = 80 %
  EXPECT_EQ(b.servo, SERVO_BACK);
  EXPECT_EQ(b.target, at(3, 40));   // 50 - 60/2 = 20 %
  // lowered to MinHeight then raised to MaxHeight before the small feet move
  Move h = r.moves[r.moves.size() - 3];
  EXPECT_EQ(h.servo, SERVO_HEIGHT);
  EXPECT_EQ(h.target, at(1, 160));
}

TEST_F(Gait, SecondMovementNormalisesFirst) {
  Runner r;
  r.run({-60, 40, 40, 0, 100, 2});
  ASSERT_TRUE(r.finished);
  EXPECT_EQ(gait_result()->done, 2);
  // After the first movement: find the normalisation of the second one.
  std::vector<std::pair<int, uint16_t>> tail = {
      {SERVO_HEIGHT, at(1, 0)},   {SERVO_FRONT, at(2, 100)},  {SERVO_BACK, at(3, 100)},
      {SERVO_HEIGHT, at(1, 200)}, {SERVO_BIG_FOOT, at(0, 100)}, {SERVO_HEIGHT, at(1, 0)},
      {SERVO_BIG_FOOT, at(0, 40)}, {SERVO_HEIGHT, at(1, 200)}, {SERVO_FRONT, at(2, 140)},
      {SERVO_BACK, at(3, 140)}};
  ASSERT_GE(r.moves.size(), tail.size());
  size_t off = r.moves.size() - tail.size();
  for (size_t i = 0; i < tail.size(); i++) {
    EXPECT_EQ(r.moves[off + i].servo, tail[i].first) << i;
    EXPECT_EQ(r.moves[off + i].target, tail[i].second) << i;
  }
}

TEST_F(Gait, StopHoldsThePoseWithinOneFrame) {
  Runner r;
  GaitMove m = {100, 100, 100, 0, 100, 3};
  gait_start(&m, 0);
  r.step(40);  // in the middle of the first height change
  ASSERT_TRUE(gait_running());
  ASSERT_FALSE(servo_reached());
  EXPECT_TRUE(gait_stop(r.now_ms));
  uint16_t held[4];
  for (int i = 0; i < 4; i++) {
    held[i] = servo_pos_us((uint8_t)i);
    EXPECT_EQ(servo_target_us((uint8_t)i), held[i]);
  }
  for (int f = 0; f < 50; f++) {
    servo_frame();
    EXPECT_FALSE(gait_poll(r.now_ms));
  }
  for (int i = 0; i < 4; i++) EXPECT_EQ(servo_pos_us((uint8_t)i), held[i]);
  const GaitResult *g = gait_result();
  EXPECT_TRUE(g->stopped);
  EXPECT_EQ(g->done, 0);
  EXPECT_EQ(g->asked, 3);
  EXPECT_EQ(g->ms, 40u * SERVO_FRAME_US / 1000);
  EXPECT_FALSE(gait_running());
  EXPECT_FALSE(gait_stop(r.now_ms));  // nothing left to stop
}

TEST_F(Gait, AlreadyThereTakesNoTime) {
  Runner r;
  r.run({0, 0, 0, 0, 0, 1});
  ASSERT_TRUE(r.finished);
  // height 0 -> 100 -> 0 in normalisation; everything else already in place
  EXPECT_EQ(gait_result()->ms, (500u + 1000u + 1000u) / SERVO_MAX_SPEED_US_PER_FRAME * SERVO_FRAME_US / 1000);
}
