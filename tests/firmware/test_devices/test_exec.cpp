// The executor and the background work over the host HAL: what every command does, the busy rule,
// where a MOVE's reply goes (console or REST), STOP, and the hardware error paths.
#include <gtest/gtest.h>
#include <deque>
#include <string>
#include "background.h"
#include "exec.h"
#include "config.h"
#include "gait.h"
#include "hal_host.h"
#include "imu.h"
#include "servo.h"
#include "sonar.h"
#include "twi_host.h"

static std::deque<uint8_t> usb_in;
static std::string usb_out;
static int16_t usb_read(void) {
  if (usb_in.empty()) return -1;
  uint8_t b = usb_in.front();
  usb_in.pop_front();
  return b;
}
static void usb_write(const uint8_t *b, uint16_t n) { usb_out.append((const char *)b, n); }

struct Answer {
  uint16_t status;
  std::string json;
};

static Answer call(uint8_t origin, const std::string &text) {
  LineBuffer lb;
  line_reset(&lb);
  uint8_t st = LINE_MORE;
  for (char c : text + "\n") st = line_feed(&lb, (uint8_t)c);
  char buf[300];
  Reply r;
  reply_init(&r, buf, sizeof buf);
  uint16_t status = exec_line(origin, &lb, st, &r);
  EXPECT_FALSE(r.overflow);
  return {status, std::string(buf, r.len)};
}

// What main.cpp gives the REST server: the reply of a MOVE it started, once it has ended.
static bool rest_move_done(Reply *r) {
  if (exec_move_waiting() != ORIGIN_REST) return false;
  exec_move_reply(r);
  return true;
}

class Exec : public ::testing::Test {
 protected:
  void SetUp() override {
    hal_host_reset();
    twi_host_reset();
    gait_stop(0);
    servo_init();
    imu_init();
    sonar_reset();
    usb_in.clear();
    usb_out.clear();
    exec_init(false);
    background_init(usb_read, usb_write);
  }
  // Frames of the servo ISR, each followed by the main loop's background work.
  void frames(int n) {
    for (int i = 0; i < n; i++) {
      servo_frame();
      hal_host_advance(SERVO_FRAME_US);
      background_poll();
    }
  }
  void type(const std::string &s) {
    usb_in.insert(usb_in.end(), s.begin(), s.end());
    background_poll();
  }
};

TEST_F(Exec, SonarReadingsAndNull) {
  hal_host.sonar[1].width_us = 2403;  // 412 mm
  EXPECT_EQ(call(ORIGIN_USB, "US,1,3").json, "{\"us\":1,\"mm\":[412,412,412]}");
  hal_host.sonar[1].present = false;
  EXPECT_EQ(call(ORIGIN_USB, "us/1").json, "{\"us\":1,\"mm\":[null]}");
}

TEST_F(Exec, EchoStuckIsAnErrorAndTheLastError) {
  hal_host.sonar[2].stuck = true;
  Answer a = call(ORIGIN_REST, "us/2/5");
  EXPECT_EQ(a.status, 424);
  EXPECT_EQ(a.json, "{\"err\":9,\"name\":\"echo_stuck\"}");
  EXPECT_NE(call(ORIGIN_USB, "STATUS").json.find(",\"err\":9}"), std::string::npos);
}

TEST_F(Exec, ImuErrorsAndReading) {
  twi_host.present = false;
  Answer a = call(ORIGIN_USB, "IMU");
  EXPECT_EQ(a.status, 424);
  EXPECT_EQ(a.json, "{\"err\":10,\"name\":\"imu_absent\"}");
  twi_host.present = true;
  twi_host.regs[0x3F] = 0x40;  // az = 16384: 1 g
  EXPECT_EQ(call(ORIGIN_USB, "imu").json,
            "{\"ax_mg\":0,\"ay_mg\":0,\"az_mg\":1000,\"gx_cdps\":0,\"gy_cdps\":0,\"gz_cdps\":0,\"temp_cC\":3653,"
            "\"yaw_cdeg\":0}");
}

TEST_F(Exec, ImuYawIsTheTurnOfTheLastMove) {
  twi_host.regs[0x47] = 0x05;  // gz = 1310: 10 deg/s for the whole gait and its settling
  twi_host.regs[0x48] = 0x1E;
  type("MOVE,-60,0,0,0,100,1\n");
  frames(400);
  ASSERT_EQ(usb_out, "{\"move\":1,\"done\":1,\"ms\":3800}\n");
  // (3.8 s + IMU_YAW_SETTLE_MS) at 10 deg/s, read every frame of 20 ms (IMU_YAW_PERIOD_MS 10)
  std::string want = "\"yaw_cdeg\":" + std::to_string(3800 + IMU_YAW_SETTLE_MS) + "}";
  std::string j = call(ORIGIN_USB, "IMU").json;
  EXPECT_NE(j.find(want), std::string::npos) << j;
  frames(100);  // idle: no more sum
  EXPECT_NE(call(ORIGIN_USB, "IMU").json.find(want), std::string::npos);
  twi_host.regs[0x47] = 0xFA;  // -10 deg/s, and a STOP after 0.6 s
  twi_host.regs[0x48] = 0xE2;
  type("MOVE,100,100,100,0,100,5\n");
  frames(30);
  type("STOP\n");
  frames(IMU_YAW_SETTLE_MS / 20 + 2);
  want = "\"yaw_cdeg\":-" + std::to_string(600 + IMU_YAW_SETTLE_MS) + "}";
  j = call(ORIGIN_USB, "IMU").json;
  EXPECT_NE(j.find(want), std::string::npos) << j;
}

TEST_F(Exec, ImuYawKeepsSamplingThroughAUsInItsSettling) {
  twi_host.regs[0x47] = 0x05;  // gz = 1310: 10 deg/s while the gait runs
  twi_host.regs[0x48] = 0x1E;
  type("MOVE,-60,0,0,0,100,1\n");
  frames(190);                 // the gait's 3.8 s: the reply is out, the sum settles for IMU_YAW_SETTLE_MS
  ASSERT_EQ(usb_out, "{\"move\":1,\"done\":1,\"ms\":3800}\n");
  twi_host.regs[0x47] = 0;     // the body is still from here on
  twi_host.regs[0x48] = 0;
  hal_host.sonar[0].width_us = 2403;
  // a scan right after the reply: its ping gaps (SONAR_PING_GAP_MS each) outlast the settling
  static_assert(9 * SONAR_PING_GAP_MS > IMU_YAW_SETTLE_MS, "the US below must span the settling");
  ASSERT_EQ(call(ORIGIN_USB, "US,0,10").status, 200);
  frames(1);                   // the main loop between the two commands closes the sum
  std::string j = call(ORIGIN_USB, "IMU").json;
  size_t at = j.find("\"yaw_cdeg\":");
  ASSERT_NE(at, std::string::npos) << j;
  int yaw = std::stoi(j.substr(at + 11));
  // the gait's 3.8 s at 10 deg/s, and at most a sampling period or two of it held past its end; unsampled, the
  // sum would hold the 10 deg/s over the whole settling (+IMU_YAW_SETTLE_MS cdeg)
  EXPECT_GE(yaw, 3800);
  EXPECT_LE(yaw, 3800 + 2 * IMU_YAW_PERIOD_MS + 20) << j;
}

TEST_F(Exec, ServoSetThenRamps) {
  EXPECT_EQ(call(ORIGIN_USB, "SERVO,2,1600").json, "{\"servo\":2,\"us\":1600}");
  EXPECT_EQ(call(ORIGIN_USB, "SERVO,2").json, "{\"servo\":2,\"us\":1500}");  // not there yet
  frames(5);
  EXPECT_EQ(call(ORIGIN_USB, "SERVO,2").json, "{\"servo\":2,\"us\":1600}");
  EXPECT_EQ(call(ORIGIN_USB, "SERVO,2,2001").status, 400);  // beyond SERVO2_MAX_US
}

TEST_F(Exec, ConsoleModeKeptInEeprom) {
  EXPECT_EQ(exec_stored_console(), 0);  // erased EEPROM
  EXPECT_EQ(call(ORIGIN_USB, "CONSOLE,1").json, "{\"console\":1,\"active\":0}");
  EXPECT_EQ(hal_host.eeprom[EEPROM_CONSOLE_ADDR], EEPROM_CONSOLE_MAGIC | 1);
  EXPECT_EQ(exec_stored_console(), 1);
  hal_host.eeprom_fails = true;
  Answer a = call(ORIGIN_USB, "CONSOLE,0");
  EXPECT_EQ(a.status, 424);
  EXPECT_EQ(a.json, "{\"err\":13,\"name\":\"eeprom_write\"}");
  EXPECT_EQ(call(ORIGIN_USB, "CONSOLE").json, "{\"console\":1,\"active\":0}");
}

TEST_F(Exec, MoveOnTheUsbConsoleRepliesWhenDone) {
  type("MOVE,-60,0,0,0,100,1\n");
  EXPECT_EQ(usb_out, "");
  type("US,0\n");  // refused while the legs move
  EXPECT_EQ(usb_out, "{\"err\":8,\"name\":\"busy\"}\n");
  usb_out.clear();
  type("STATUS\n");
  EXPECT_NE(usb_out.find("\"gait\":\"moving\""), std::string::npos);
  usb_out.clear();
  frames(400);
  EXPECT_EQ(usb_out, "{\"move\":1,\"done\":1,\"ms\":3800}\n");
  EXPECT_EQ(servo_pos_us(SERVO_BIG_FOOT), servo_half_pct_to_us(SERVO_BIG_FOOT, 40));
}

TEST_F(Exec, StopMidGaitAnswersBoth) {
  type("MOVE,100,100,100,0,100,5\n");
  frames(30);
  type("STOP\n");
  EXPECT_EQ(usb_out.substr(0, 29), "{\"stop\":true,\"was\":\"moving\"}\n");
  frames(1);
  EXPECT_EQ(usb_out.substr(29), "{\"move\":5,\"done\":0,\"ms\":600,\"stopped\":true}\n");
  uint16_t held = servo_pos_us(SERVO_HEIGHT);
  frames(20);
  EXPECT_EQ(servo_pos_us(SERVO_HEIGHT), held);
  usb_out.clear();
  type("STOP\n");
  EXPECT_EQ(usb_out, "{\"stop\":true,\"was\":\"idle\"}\n");
}

TEST_F(Exec, RestMoveIsDeferredToTheServer) {
  Answer a = call(ORIGIN_REST, "move/0/0/0/0/0/1");
  EXPECT_EQ(a.status, EXEC_DEFERRED);
  EXPECT_EQ(a.json, "");
  char buf[64];
  Reply r;
  reply_init(&r, buf, sizeof buf);
  EXPECT_FALSE(rest_move_done(&r));
  EXPECT_EQ(call(ORIGIN_REST, "move/0/0/0/0/0/1").status, 409);  // one gait at a time
  frames(200);
  EXPECT_EQ(usb_out, "");  // not the console's move
  ASSERT_TRUE(rest_move_done(&r));
  EXPECT_EQ(std::string(buf, r.len), "{\"move\":1,\"done\":1,\"ms\":2500}");
  EXPECT_FALSE(rest_move_done(&r));  // once
}

TEST_F(Exec, LineErrorsAndUnknownCommands) {
  Answer a = call(ORIGIN_REST, std::string(64, 'A'));
  EXPECT_EQ(a.status, 413);
  EXPECT_EQ(a.json, "{\"err\":5,\"name\":\"line_too_long\"}");
  EXPECT_EQ(call(ORIGIN_REST, "digital/13").status, 404);
  EXPECT_EQ(call(ORIGIN_USB, "").json, "{\"err\":7,\"name\":\"empty_command\"}");
}

TEST_F(Exec, StatusReportsThePose) {
  std::string s = call(ORIGIN_USB, "status").json;
  EXPECT_EQ(s.rfind("{\"fw\":\"" FW_VERSION "\",\"up_ms\":", 0), 0u);
  EXPECT_NE(s.find("\"reset\":\"power\",\"ram_free\":1000,\"gait\":\"idle\",\"servo_us\":[1500,1500,1500,1500]"),
            std::string::npos);
}
