// Fuzz run (a million inputs) of the line parser; the native build has ASan and UBSan on, so any
// out-of-bounds access or undefined behaviour fails the run. The Bridge decoder's is in test_link.
#include <gtest/gtest.h>
#include <random>
#include <string>
#include "config.h"
#include "line_check.h"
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
    bool parsed;
    ASSERT_NO_FATAL_FAILURE(check_finished_line(lb, st, &parsed));
    (parsed ? replies : errors)++;
    line_reset(&lb);
  }
  EXPECT_GT(replies, 50000);  // the mutations keep many lines valid, so deep paths are reached
  EXPECT_GT(errors, 400000);
}

