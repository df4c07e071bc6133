// The line console: one reply per line, each ending in LF, replies in chunks; empty lines ignored;
// a deferred reply (MOVE) sent later with console_send.
#include <gtest/gtest.h>
#include <deque>
#include <string>
#include "console.h"

static std::deque<uint8_t> input;
static std::string output;
static int writes;
static int16_t read_byte(void) {
  if (input.empty()) return -1;
  uint8_t b = input.front();
  input.pop_front();
  return b;
}
static void write_bytes(const uint8_t *b, uint16_t n) {
  output.append((const char *)b, n);
  writes++;
}

static uint16_t exec_echo(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r) {
  EXPECT_EQ(origin, ORIGIN_USB);
  Command cmd;
  uint8_t err = state == LINE_ERROR ? line->error : proto_parse(line->buf, &cmd);
  if (err) {
    reply_error(r, err);
    return error_http(err);
  }
  if (cmd.id == CMD_MOVE) return EXEC_DEFERRED;
  if (cmd.id == CMD_US) {
    int16_t mm[32];
    for (int i = 0; i < cmd.arg[1]; i++) mm[i] = (int16_t)(i % 3 ? 1000 + i : -1);
    reply_us(r, (uint8_t)cmd.arg[0], mm, (uint8_t)cmd.arg[1]);
  } else {
    reply_stop(r, false);
  }
  return 200;
}

class ConsoleTest : public ::testing::Test {
 protected:
  Console c;
  void SetUp() override {
    input.clear();
    output.clear();
    writes = 0;
    console_init(&c, ORIGIN_USB, read_byte, write_bytes);
  }
  void type(const std::string &s) { input.insert(input.end(), s.begin(), s.end()); }
  void poll_all() {
    for (int i = 0; i < 100 && !input.empty(); i++) console_poll(&c, exec_echo, 64);
  }
};

TEST_F(ConsoleTest, OneReplyPerLine) {
  type("stop\r\n\n\nfoo\n");
  poll_all();
  EXPECT_EQ(output, "{\"stop\":true,\"was\":\"idle\"}\n{\"err\":1,\"name\":\"unknown_command\"}\n");
}

TEST_F(ConsoleTest, LongReplyGoesOutInChunks) {
  type("US,1,32\n");
  poll_all();
  ASSERT_GT(output.size(), (size_t)CONSOLE_CHUNK);
  EXPECT_EQ(output.substr(0, 19), "{\"us\":1,\"mm\":[null,");
  EXPECT_EQ(output.back(), '\n');
  EXPECT_GE(writes, (int)(output.size() / CONSOLE_CHUNK));
}

TEST_F(ConsoleTest, DeferredReplyComesLater) {
  type("MOVE,0,0,0,0,100,1\nSTOP\n");
  poll_all();
  EXPECT_EQ(output, "{\"stop\":true,\"was\":\"idle\"}\n");
  console_send(&c, [](Reply *r) {
    const GaitResult g = {1, 0, 410, true};
    reply_move(r, &g);
  });
  EXPECT_EQ(output, "{\"stop\":true,\"was\":\"idle\"}\n{\"move\":1,\"done\":0,\"ms\":410,\"stopped\":true}\n");
}

TEST_F(ConsoleTest, OverlongLineAnsweredOnceItEnds) {
  type(std::string(200, 'x'));
  poll_all();
  EXPECT_EQ(output, "");
  type("\n");
  poll_all();
  EXPECT_EQ(output, "{\"err\":5,\"name\":\"line_too_long\"}\n");
}

TEST_F(ConsoleTest, PollIsBoundedPerCall) {
  type(std::string(1000, 'a'));
  console_poll(&c, exec_echo, 64);
  EXPECT_EQ(input.size(), 1000u - 64u);
}
