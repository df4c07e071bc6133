// Sonar through the fake HAL: conversion, the echo timeouts, echo_stuck, the ping gap and the
// order of the mux and trigger signals.
#include <gtest/gtest.h>
#include "config.h"
#include "hal_host.h"
#include "mux.h"
#include "sonar.h"

class Sonar : public ::testing::Test {
 protected:
  void SetUp() override {
    hal_host_reset();
    hal_init();
    sonar_reset();
    hal_host.writes.clear();
  }
  static uint32_t width_for_mm(double mm) { return (uint32_t)(mm * 2.0 / (SONAR_SPEED_OF_SOUND_MM_S / 1e6) + 0.5); }
};

TEST(SonarMath, TicksToMillimetres) {
  EXPECT_EQ(sonar_ticks_to_mm(0), 0);
  // 5831 us round trip at 343 m/s is 1000 mm; 0.5 us ticks
  EXPECT_EQ(sonar_ticks_to_mm(11662), 1000);
  for (uint32_t t = 0; t <= SONAR_ECHO_MAX_US * 2; t += 7) {
    double exact = t / 2.0 * 1e-6 * SONAR_SPEED_OF_SOUND_MM_S / 2.0;
    ASSERT_NEAR(sonar_ticks_to_mm((uint16_t)t), exact, 0.8) << t;  // rounding + the 16.16 constant
  }
}

TEST_F(Sonar, MeasuresEachSensorWithinAMillimetre) {
  const double mm[4] = {412.0, 20.0, 3999.0, 1234.0};
  for (int s = 0; s < 4; s++) hal_host.sonar[s].width_us = width_for_mm(mm[s]);
  for (int s = 0; s < 4; s++) EXPECT_NEAR(sonar_ping((uint8_t)s), mm[s], 1.0) << s;
}

TEST_F(Sonar, RiseDelayDoesNotCount) {
  hal_host.sonar[0].width_us = width_for_mm(500);
  hal_host.sonar[0].rise_us = 2270;  // a slow module
  EXPECT_NEAR(sonar_ping(0), 500, 1);
}

TEST_F(Sonar, NoEchoIsNotADistance) {
  hal_host.sonar[1].present = false;
  uint64_t t0 = hal_host.now_us;
  EXPECT_EQ(sonar_ping(1), SONAR_NO_ECHO);
  EXPECT_LE(hal_host.now_us - t0, (uint64_t)SONAR_RISE_TIMEOUT_US + 200);
}

TEST_F(Sonar, EchoLongerThanTheMaximumIsNoEcho) {
  hal_host.sonar[2].width_us = 38000;  // HC-SR04 with nothing in range
  uint64_t t0 = hal_host.now_us;
  EXPECT_EQ(sonar_ping(2), SONAR_NO_ECHO);
  EXPECT_LE(hal_host.now_us - t0, 500u + SONAR_ECHO_MAX_US + 200u);
}

TEST_F(Sonar, EchoOfAnotherChannelIsNotHeard) {
  hal_host.sonar[0].present = false;
  hal_host.sonar[3].width_us = 2000;
  EXPECT_EQ(sonar_ping(0), SONAR_NO_ECHO);
}

TEST_F(Sonar, EchoHighBeforeTheTriggerIsStuck) {
  hal_host.sonar[3].stuck = true;
  EXPECT_EQ(sonar_ping(3), SONAR_STUCK);
  EXPECT_EQ(hal_host.triggers, 0u);  // no trigger into a line that is already high
  EXPECT_TRUE(hal_host.level[HAL_TRIG_INH]);
  EXPECT_TRUE(hal_host.level[HAL_ECHO_INH]);
}

TEST_F(Sonar, TriggerIsLongEnough) {
  hal_host.sonar[0].width_us = 1000;
  sonar_ping(0);
  EXPECT_GE(hal_host.shortest_trigger_us, 10u);
}

TEST_F(Sonar, PingsAreAtLeastTheGapApart) {
  hal_host.sonar[0].width_us = 300;
  std::vector<uint64_t> fired;
  for (int i = 0; i < 5; i++) {
    sonar_ping(0);
    fired.push_back(hal_host.fired_at_us);
  }
  for (size_t i = 1; i < fired.size(); i++) EXPECT_GE(fired[i] - fired[i - 1], SONAR_PING_GAP_MS * 1000u);
  EXPECT_GT(hal_host.wdt_pets, 0u);  // the wait pets the watchdog
}

TEST_F(Sonar, MuxSelectionOrder) {
  hal_host.sonar[2].width_us = 600;
  sonar_ping(2);
  const auto &w = hal_host.writes;
  // Select lines change only while both muxes are inhibited; the trigger fires with channel 2
  // selected and both muxes enabled; both are inhibited again at the end.
  bool trig_inh = true, echo_inh = true, a = false, b = false;
  int trigger_edges = 0;
  for (const HalHostWrite &e : w) {
    if (e.signal == HAL_SEL_A || e.signal == HAL_SEL_B) {
      EXPECT_TRUE(trig_inh && echo_inh);
    }
    if (e.signal == HAL_TRIG_INH) trig_inh = e.level;
    if (e.signal == HAL_ECHO_INH) echo_inh = e.level;
    if (e.signal == HAL_SEL_A) a = e.level;
    if (e.signal == HAL_SEL_B) b = e.level;
    if (e.signal == HAL_TRIG) {
      trigger_edges++;
      EXPECT_FALSE(trig_inh);
      EXPECT_FALSE(echo_inh);
      EXPECT_FALSE(a);
      EXPECT_TRUE(b);
    }
  }
  EXPECT_EQ(trigger_edges, 2);
  EXPECT_TRUE(trig_inh);
  EXPECT_TRUE(echo_inh);
  ASSERT_GE(w.size(), 2u);
  EXPECT_EQ(w[w.size() - 2].signal, HAL_TRIG_INH);
  EXPECT_EQ(w.back().signal, HAL_ECHO_INH);
}

TEST_F(Sonar, EveryChannelSelectsItsLines) {
  for (uint8_t ch = 0; ch < 4; ch++) {
    mux_enable(ch);
    EXPECT_EQ(hal_host_channel(), ch);
    EXPECT_FALSE(hal_host.level[HAL_TRIG_INH]);
    mux_disable();
    EXPECT_TRUE(hal_host.level[HAL_TRIG_INH]);
    EXPECT_TRUE(hal_host.level[HAL_ECHO_INH]);
  }
}
