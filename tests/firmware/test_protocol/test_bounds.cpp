// Every argument bound of every command, the line rules (length, CR, bad bytes) and replies.
#include <gtest/gtest.h>
#include <random>
#include <string>
#include "config.h"
#include "line_check.h"
#include "protocol.h"
#include "reply.h"

static uint8_t parse(const std::string &s, Command *cmd) { return proto_parse(s.c_str(), cmd); }

struct Bound {
  const char *prefix;  // command with the arguments before the one under test
  const char *suffix;  // the arguments after it
  int lo, hi;
};

TEST(Bounds, EveryArgumentAtAndBeyondItsLimits) {
  const Bound bounds[] = {
      {"US,", ",1", 0, SONAR_COUNT - 1},
      {"US,0,", "", 1, SONAR_MAX_READINGS},
      {"MOVE,", ",0,0,0,100,1", -100, 100},
      {"MOVE,0,", ",0,0,100,1", -100, 100},
      {"MOVE,0,0,", ",0,100,1", -100, 100},
      {"MOVE,0,0,0,", ",100,1", 0, 100},
      {"MOVE,0,0,0,0,", ",1", 0, 100},
      {"MOVE,0,0,0,0,100,", "", 1, MOVE_MAX_COUNT},
      {"SERVO,", ",1500", 0, SERVO_COUNT - 1},
      {"SERVO,0,", "", SERVO0_MIN_US, SERVO0_MAX_US},
      {"SERVO,1,", "", SERVO1_MIN_US, SERVO1_MAX_US},
      {"SERVO,2,", "", SERVO2_MIN_US, SERVO2_MAX_US},
      {"SERVO,3,", "", SERVO3_MIN_US, SERVO3_MAX_US},
      {"CONSOLE,", "", 0, 1},
  };
  for (const Bound &b : bounds) {
    Command cmd;
    auto line = [&](int v) { return std::string(b.prefix) + std::to_string(v) + b.suffix; };
    EXPECT_EQ(parse(line(b.lo), &cmd), ERR_NONE) << line(b.lo);
    EXPECT_EQ(parse(line(b.hi), &cmd), ERR_NONE) << line(b.hi);
    EXPECT_EQ(parse(line(b.lo - 1), &cmd), ERR_OUT_OF_RANGE) << line(b.lo - 1);
    EXPECT_EQ(parse(line(b.hi + 1), &cmd), ERR_OUT_OF_RANGE) << line(b.hi + 1);
    EXPECT_EQ(parse(line(999999), &cmd), ERR_OUT_OF_RANGE) << line(999999);
    EXPECT_EQ(parse(line(-999999), &cmd), ERR_OUT_OF_RANGE) << line(-999999);
  }
}

TEST(Bounds, ArgumentsAndDefaults) {
  Command cmd;
  ASSERT_EQ(parse("move,-60,10,-20,5,95,7", &cmd), ERR_NONE);
  EXPECT_EQ(cmd.id, CMD_MOVE);
  EXPECT_EQ(cmd.argc, 6);
  const int16_t want[6] = {-60, 10, -20, 5, 95, 7};
  for (int i = 0; i < 6; i++) EXPECT_EQ(cmd.arg[i], want[i]);
  ASSERT_EQ(parse("US,2", &cmd), ERR_NONE);
  EXPECT_EQ(cmd.argc, 1);
  EXPECT_EQ(cmd.arg[1], 1);  // one reading by default
  ASSERT_EQ(parse("SERVO,3", &cmd), ERR_NONE);
  EXPECT_EQ(cmd.argc, 1);
  ASSERT_EQ(parse("\tstatus\t", &cmd), ERR_NONE);
  EXPECT_EQ(cmd.id, CMD_STATUS);
}

TEST(Bounds, ArgumentCountsOfEveryCommand) {
  Command cmd;
  EXPECT_EQ(parse("IMU/", &cmd), ERR_NONE);
  EXPECT_EQ(parse("IMU,,", &cmd), ERR_BAD_ARGUMENT_COUNT);
  EXPECT_EQ(parse("US,0,1,", &cmd), ERR_NONE);
  EXPECT_EQ(parse("US,0,1,,", &cmd), ERR_BAD_ARGUMENT_COUNT);
  EXPECT_EQ(parse("SERVO,1,1500,1", &cmd), ERR_BAD_ARGUMENT_COUNT);
  EXPECT_EQ(parse("CONSOLE,1,1", &cmd), ERR_BAD_ARGUMENT_COUNT);
  EXPECT_EQ(parse("MOVE,1,1,1,1,1,1,1,1,1,1,1,1", &cmd), ERR_BAD_ARGUMENT_COUNT);
  EXPECT_EQ(parse("US,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23,24,25,26", &cmd),
            ERR_BAD_ARGUMENT_COUNT);
}

TEST(Bounds, Numbers) {
  Command cmd;
  EXPECT_EQ(parse("SERVO,0,+1500", &cmd), ERR_NONE);
  EXPECT_EQ(parse("SERVO,0,001500", &cmd), ERR_NONE);
  EXPECT_EQ(cmd.arg[1], 1500);
  EXPECT_EQ(parse("SERVO,0,000000001500", &cmd), ERR_NONE);  // leading zeros, any number of digits
  EXPECT_EQ(cmd.arg[1], 1500);
  EXPECT_EQ(parse("SERVO,0,100000000001500", &cmd), ERR_OUT_OF_RANGE);  // saturates, never wraps into range
  EXPECT_EQ(parse("SERVO,0,-100000000001500", &cmd), ERR_OUT_OF_RANGE);
  EXPECT_EQ(parse("SERVO,0,+", &cmd), ERR_NOT_A_NUMBER);
  EXPECT_EQ(parse("SERVO,0,--1", &cmd), ERR_NOT_A_NUMBER);
  EXPECT_EQ(parse("SERVO,0,1 5", &cmd), ERR_BAD_ARGUMENT_COUNT);  // a blank separates
  EXPECT_EQ(parse("SERVO,0,- 5", &cmd), ERR_BAD_ARGUMENT_COUNT);
  EXPECT_EQ(parse("SERVO,0,0x10", &cmd), ERR_NOT_A_NUMBER);
  EXPECT_EQ(parse("US,1e1", &cmd), ERR_NOT_A_NUMBER);
  EXPECT_EQ(parse("US,-0", &cmd), ERR_NONE);
}

static uint8_t feed(LineBuffer *lb, const std::string &s) {
  uint8_t st = LINE_MORE;
  for (char c : s) st = line_feed(lb, (uint8_t)c);
  return st;
}

TEST(Lines, LengthLimitAndRecovery) {
  LineBuffer lb;
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, std::string(LINE_MAX, 'a') + "\r\n"), LINE_READY);
  EXPECT_EQ(lb.len, LINE_MAX);
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, std::string(LINE_MAX + 1, 'a') + "\n"), LINE_ERROR);
  EXPECT_EQ(lb.error, ERR_LINE_TOO_LONG);
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, std::string(1000, 'x') + "\n"), LINE_ERROR);  // far too long: still bounded
  EXPECT_EQ(lb.error, ERR_LINE_TOO_LONG);
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, "STATUS\n"), LINE_READY);  // the next line is whole again
  EXPECT_EQ(std::string(lb.buf), "STATUS");
}

TEST(Lines, CarriageReturnOnlyBeforeTheLineFeed) {
  LineBuffer lb;
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, "US,0\r\n"), LINE_READY);
  EXPECT_EQ(std::string(lb.buf), "US,0");
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, "US\r,0\n"), LINE_ERROR);
  EXPECT_EQ(lb.error, ERR_BAD_CHARACTER);
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, "\n"), LINE_READY);  // empty: the consoles ignore it
  EXPECT_EQ(lb.len, 0);
  Command cmd;
  EXPECT_EQ(proto_parse(lb.buf, &cmd), ERR_EMPTY_COMMAND);
}

TEST(Lines, BadBytesAndTooLongTogether) {
  LineBuffer lb;
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, std::string("US\x7f") + "\n"), LINE_ERROR);
  EXPECT_EQ(lb.error, ERR_BAD_CHARACTER);
  line_reset(&lb);
  EXPECT_EQ(feed(&lb, std::string("\x01") + std::string(80, 'a') + "\n"), LINE_ERROR);
  EXPECT_EQ(lb.error, ERR_LINE_TOO_LONG);  // discarded whole
}

TEST(Lines, RandomBytesAlwaysEndInAReplyOrAnError) {
  std::mt19937 rng(12345);
  LineBuffer lb;
  line_reset(&lb);
  int lines = 0;
  for (int i = 0; i < 200000; i++) {
    uint8_t b = (uint8_t)(rng() % 8 == 0 ? '\n' : rng() & 0xFF);
    uint8_t st = line_feed(&lb, b);
    ASSERT_LE(lb.len, LINE_MAX + 1);  // while it arrives: one more, which may be the CR of a CR LF
    if (st == LINE_MORE) continue;
    lines++;
    bool parsed;
    ASSERT_NO_FATAL_FAILURE(check_finished_line(lb, st, &parsed));
    line_reset(&lb);
  }
  EXPECT_GT(lines, 10000);
}

static std::string render(void (*fn)(Reply *)) {
  char buf[300];
  Reply r;
  reply_init(&r, buf, sizeof buf);
  fn(&r);
  EXPECT_FALSE(r.overflow);
  return std::string(buf, r.len);
}

TEST(Replies, StatusStopConsoleHeader) {
  EXPECT_EQ(render([](Reply *r) {
              StatusData s = {81234, 0x01, 1012, false, {1500, 1500, 1500, 1500}, true, 120, 118, 0, 0, 0, 0};
              reply_status(r, &s);
            }),
            "{\"fw\":\"" FW_VERSION "\",\"up_ms\":81234,\"reset\":\"power\",\"ram_free\":1012,\"gait\":\"idle\","
            "\"servo_us\":[1500,1500,1500,1500],\"link\":{\"up\":true,\"rx\":120,\"tx\":118,\"crc\":0,\"retry\":0,"
            "\"restart\":0},\"err\":0}");
  EXPECT_LE(render([](Reply *r) {  // the longest STATUS fits the REST buffer with its header
              StatusData s = {4294967295u, 0, 65535, true, {2500, 2500, 2500, 2500}, false, 4294967295u,
                              4294967295u, 4294967295u, 4294967295u, 4294967295u, 13};
              reply_status(r, &s);
            }).size() + 47,
            300u);
  EXPECT_EQ(render([](Reply *r) {
              StatusData s = {0, 0x08 | 0x01, 0, true, {1000, 2000, 1200, 1800}, false, 0, 0, 0, 0, 0, 9};
              reply_status(r, &s);
            }).find("\"reset\":\"watchdog\""),
            std::string("{\"fw\":\"" FW_VERSION "\",\"up_ms\":0,").size());
  EXPECT_EQ(render([](Reply *r) { reply_stop(r, true); }), "{\"stop\":true,\"was\":\"moving\"}");
  EXPECT_EQ(render([](Reply *r) { reply_stop(r, false); }), "{\"stop\":true,\"was\":\"idle\"}");
  EXPECT_EQ(render([](Reply *r) { reply_console(r, 1, 0); }), "{\"console\":1,\"active\":0}");
  EXPECT_EQ(render([](Reply *r) {
              const GaitResult g = {2, 0, 410, true};
              reply_move(r, &g);
            }),
            "{\"move\":2,\"done\":0,\"ms\":410,\"stopped\":true}");
  EXPECT_EQ(render([](Reply *r) { reply_header(r, 409); }),
            "Status: 409\r\nContent-Type: application/json\r\n\r\n");
  EXPECT_EQ(render([](Reply *r) { reply_int(r, -2147483647 - 1); }), "-2147483648");
  EXPECT_EQ(render([](Reply *r) { reply_int(r, 0); }), "0");
  EXPECT_EQ(render([](Reply *r) { reply_uint(r, 4294967295u); }), "4294967295");
}

TEST(Replies, EveryErrorHasANameAndStatus) {
  char name[24];
  for (uint8_t c = 1; c <= ERROR_COUNT; c++) {
    EXPECT_STRNE(error_name(c, name, sizeof name), "");
    uint16_t http = error_http(c);
    EXPECT_TRUE(http >= 400 && http < 500) << (int)c;
  }
  EXPECT_STREQ(error_name(0, name, sizeof name), "");
  EXPECT_STREQ(error_name(ERROR_COUNT + 1, name, sizeof name), "");
  EXPECT_EQ(error_http(5), 413);
  EXPECT_EQ(error_http(8), 409);
}

TEST(Replies, OverflowIsFlaggedNeverWritten) {
  char buf[8 + 4];
  memset(buf, 0x55, sizeof buf);
  Reply r;
  reply_init(&r, buf, 8);
  reply_str(&r, "0123456789");
  EXPECT_TRUE(r.overflow);
  EXPECT_EQ(r.len, 8);
  for (int i = 8; i < 12; i++) EXPECT_EQ(buf[i], 0x55);
}
