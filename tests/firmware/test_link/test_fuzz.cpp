// Fuzz runs (a million inputs each) of the line parser and the Bridge reply decoder; the native
// build has ASan and UBSan on, so any out-of-bounds access or undefined behaviour fails the run.
#include <gtest/gtest.h>
#include <random>
#include <string>
#include "config.h"
#include "hal_host.h"
#include "link.h"
#include "protocol.h"

static const char *seeds[] = {"US,0,10", "us/3/1", "MOVE,-60,0,0,0,100,1", "move/0/60/-60/0/100/3",
                              "IMU", "STATUS", "STOP", "SERVO,2,1600", "servo/0", "CONSOLE,1", " US , 0 , 10 "};

// Random bytes, or a valid command with a few bytes replaced, inserted or cut.
static std::string make_line(std::mt19937 &rng) {
  std::string s;
  if (rng() & 1) {
    size_t n = rng() % 90;
    for (size_t i = 0; i < n; i++) s += (char)(rng() % 4 ? 0x20 + rng() % 95 : rng() & 0xFF);
  } else {
    s = seeds[rng() % (sizeof seeds / sizeof seeds[0])];
    for (int m = (int)(rng() % 4); m > 0; m--) {
      size_t at = s.empty() ? 0 : rng() % s.size();
      const char pool[] = ",/+-0123456789 \tUSMOVEIMTAPRCNXsmovei\r";
      char c = rng() % 8 ? pool[rng() % (sizeof pool - 1)] : (char)(rng() & 0xFF);
      switch (rng() % 3) {
        case 0: if (!s.empty()) s[at] = c; break;
        case 1: s.insert(at, 1, c); break;
        default: if (!s.empty()) s.erase(at, 1); break;
      }
    }
  }
  return s;
}

TEST(Fuzz, ParserMillionLines) {
  std::mt19937 rng(20261212);
  LineBuffer lb;
  line_reset(&lb);
  long replies = 0, errors = 0;
  for (long i = 0; i < 1000000; i++) {
    std::string s = make_line(rng);
    uint8_t st = LINE_MORE;
    for (char c : s) {
      st = line_feed(&lb, (uint8_t)c);
      if (c == '\n') break;
    }
    if (st == LINE_MORE) st = line_feed(&lb, '\n');
    ASSERT_NE(st, LINE_MORE);
    ASSERT_LE(lb.len, LINE_MAX);
    if (st == LINE_READY) {
      Command cmd;
      uint8_t e = proto_parse(lb.buf, lb.len, &cmd);
      ASSERT_LE(e, ERROR_COUNT);
      if (e == ERR_NONE) {
        ASSERT_NE(cmd.id, CMD_NONE);
        ASSERT_LE(cmd.argc, PROTO_MAX_ARGS);
        replies++;
      } else {
        errors++;
      }
    } else {
      errors++;
    }
    line_reset(&lb);
  }
  EXPECT_GT(replies, 50000);  // the mutations keep many lines valid, so deep paths are reached
  EXPECT_GT(errors, 400000);
}

TEST(Fuzz, DecoderMillionReplies) {
  hal_host_reset();
  hal_host.poll_step_us = 60000;  // every timeout passes in one to four polls
  link_init();
  std::mt19937 rng(4051);
  long good = 0;
  uint8_t rx[BRIDGE_RX_MAX + 8];
  std::vector<uint8_t> f;
  for (long i = 0; i < 1000000; i++) {
    hal_host.uart_tx.clear();
    hal_host.uart_rx.clear();
    uint8_t idx = link_index();
    // Mostly well-formed headers with random bodies, so the decoder goes past the first checks.
    f.clear();
    int kind = (int)(rng() % 4);
    if (kind) {
      f.push_back(0xFF);
      f.push_back(kind == 1 ? (uint8_t)rng() : idx);
      uint16_t len = (uint16_t)(rng() % 3 ? rng() % 80 : rng() & 0xFFFF);
      f.push_back((uint8_t)(len >> 8));
      f.push_back((uint8_t)len);
      size_t body = std::min<size_t>(len, rng() % 100);
      for (size_t b = 0; b < body; b++) f.push_back((uint8_t)rng());
      if (kind == 3 && body == len) {  // a valid CRC now and then
        uint16_t crc = link_crc(f.data(), (uint16_t)f.size(), 0xFFFF);
        f.push_back((uint8_t)(crc >> 8));
        f.push_back((uint8_t)crc);
      } else {
        for (int b = (int)(rng() % 3); b > 0; b--) f.push_back((uint8_t)rng());
      }
    } else {
      for (int b = (int)(rng() % 40); b > 0; b--) f.push_back((uint8_t)rng());
    }
    hal_host.uart_rx.assign(f.begin(), f.end());
    uint8_t maxlen = (uint8_t)(1 + rng() % BRIDGE_RX_MAX);
    memset(rx, 0xA5, sizeof rx);
    const uint8_t cmd[1] = {'k'};
    int16_t n = link_transfer(cmd, 1, nullptr, 0, rx, maxlen, 1);
    ASSERT_TRUE(n == LINK_FAIL || (n >= 0 && n <= maxlen));
    for (size_t b = maxlen; b < sizeof rx; b++) ASSERT_EQ(rx[b], 0xA5) << "wrote past rxmax";
    if (n >= 0) {
      good++;
      ASSERT_EQ(link_index(), (uint8_t)(idx + 1));
    } else {
      ASSERT_EQ(link_index(), idx);
    }
  }
  EXPECT_GT(good, 10000);
}
