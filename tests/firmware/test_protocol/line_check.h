// What every finished line must come to, shared by the random-byte and the fuzz tests of the parser.
#pragma once
#include <gtest/gtest.h>
#include "protocol.h"

// st is what line_feed() returned for the line's last byte (LINE_READY or LINE_ERROR). A ready line parses to
// a command within its bounds or to a numbered error; a line error is one of the two the line buffer knows.
// *parsed says whether a command came out.
inline void check_finished_line(const LineBuffer &lb, uint8_t st, bool *parsed) {
  *parsed = false;
  ASSERT_LE(lb.len, LINE_MAX);
  if (st == LINE_READY) {
    Command cmd;
    uint8_t e = proto_parse(lb.buf, &cmd);
    ASSERT_LE(e, ERROR_COUNT);
    if (e == ERR_NONE) {
      ASSERT_NE(cmd.id, CMD_NONE);
      ASSERT_LE(cmd.argc, PROTO_MAX_ARGS);
      *parsed = true;
    }
  } else {
    ASSERT_EQ(st, LINE_ERROR);
    ASSERT_TRUE(lb.error == ERR_LINE_TOO_LONG || lb.error == ERR_BAD_CHARACTER);
  }
}
