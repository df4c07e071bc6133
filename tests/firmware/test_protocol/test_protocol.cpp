// Parser, line assembly and reply formatting against tests/protocol/vectors.tsv and every bound.
#include <gtest/gtest.h>
#include <random>
#include <sstream>
#include "protocol.h"
#include "reply.h"
#include "vectors.h"

// Feeds text + LF byte by byte; returns what the firmware makes of it, in the vectors' notation.
static std::string run_line(const std::string &text) {
  LineBuffer lb;
  line_reset(&lb);
  uint8_t st = LINE_MORE;
  for (char c : text) {
    st = line_feed(&lb, (uint8_t)c);
    EXPECT_EQ(st, LINE_MORE) << "line ended early on " << text;
  }
  st = line_feed(&lb, '\n');
  char name[24];
  if (st == LINE_ERROR) return std::string("!") + error_name(lb.error, name, sizeof name);
  EXPECT_EQ(st, LINE_READY);
  Command cmd;
  uint8_t err = proto_parse(lb.buf, &cmd);
  if (err) return std::string("!") + error_name(err, name, sizeof name);
  std::ostringstream out;
  out << proto_command_name(cmd.id);
  int shown = cmd.argc;
  if (cmd.id == CMD_US) shown = 2;  // the default readings count is filled in
  for (int i = 0; i < shown; i++) out << ' ' << cmd.arg[i];
  return out.str();
}

static std::vector<std::string> split(const std::string &s) {
  std::vector<std::string> v;
  std::istringstream in(s);
  for (std::string w; in >> w;) v.push_back(w);
  return v;
}

static std::string format(const std::string &command, const std::string &data) {
  char buf[256];
  Reply r;
  reply_init(&r, buf, sizeof buf);
  std::vector<std::string> d = split(data);
  auto num = [&](size_t i) { return std::stol(d.at(i)); };
  if (command == "US") {
    std::vector<int16_t> mm;
    for (size_t i = 1; i < d.size(); i++) mm.push_back(d[i] == "-" ? -1 : (int16_t)num(i));
    reply_us(&r, (uint8_t)num(0), mm.data(), (uint8_t)mm.size());
  } else if (command == "MOVE") {
    const GaitResult g = {(uint8_t)num(0), (uint8_t)num(1), (uint32_t)num(2), d.size() > 3 && d[3] == "stopped"};
    reply_move(&r, &g);
  } else if (command == "SERVO") {
    reply_servo(&r, (uint8_t)num(0), (uint16_t)num(1));
  } else if (command == "IMU") {
    ImuReading m{(int16_t)num(0), (int16_t)num(1), (int16_t)num(2), (int16_t)num(3),
                 (int16_t)num(4), (int16_t)num(5), (int16_t)num(6), (int16_t)num(7)};
    reply_imu(&r, &m);
  } else {
    ADD_FAILURE() << "no formatter for " << command;
  }
  EXPECT_FALSE(r.overflow);
  return std::string(buf, r.len);
}

static uint8_t code_of(const std::string &name) {
  char buf[24];
  for (uint8_t c = 1; c <= ERROR_COUNT; c++)
    if (name == error_name(c, buf, sizeof buf)) return c;
  ADD_FAILURE() << "unknown error name " << name;
  return 0;
}

TEST(Vectors, AllRowsPass) {
  std::string path;
  std::vector<VectorRow> rows = load_vectors(&path);
  int parse = 0, fmt = 0, err = 0;
  for (const VectorRow &row : rows) {
    SCOPED_TRACE(path + ":" + std::to_string(row.line));
    if (row.kind == "parse") {
      EXPECT_EQ(run_line(row.cols[0]), row.cols[1]) << "input [" << row.cols[0] << "]";
      parse++;
    } else if (row.kind == "format") {
      ASSERT_EQ(row.cols.size(), 3u);
      EXPECT_EQ(format(row.cols[0], row.cols[1]), row.cols[2]);
      fmt++;
    } else if (row.kind == "error") {
      char buf[64];
      Reply r;
      reply_init(&r, buf, sizeof buf);
      reply_error(&r, code_of(row.cols[0]));
      EXPECT_EQ(std::string(buf, r.len), row.cols[1]);
      err++;
    } else {
      ADD_FAILURE() << "unknown kind " << row.kind;
    }
  }
  EXPECT_GE(parse, 60);
  EXPECT_GE(fmt, 6);
  EXPECT_GE(err, 4);
}
