// parser_shim: the firmware's own line assembly and parser (firmware/lib/protocol), compiled for the host as a
// shared object, so that Python (tests/fuzz/test_parsers_agree.py) can ask the firmware what it makes of a line.
//
//   int fw_describe(const uint8_t *bytes, size_t n, char *out, size_t cap)
//
// feeds bytes[0..n) to line_feed() as a console does (the line ends at the first LF; one is added if there is
// none), then proto_parse(), and writes the outcome in the notation of tests/protocol/vectors.tsv:
//   "US 0 10"  the command word and its arguments (defaults filled in)
//   "!name"    an error from docs/errors.csv
//   ""         an empty line, which the consoles ignore
// Returns the length written, or -1 when out is too small.
#include <stddef.h>
#include <stdio.h>
#include <string.h>
#include "protocol.h"
#include "reply.h"

extern "C" int fw_describe(const uint8_t *bytes, size_t n, char *out, size_t cap) {
  LineBuffer lb;
  line_reset(&lb);
  uint8_t st = LINE_MORE;
  for (size_t i = 0; i < n && st == LINE_MORE; i++) st = line_feed(&lb, bytes[i]);
  if (st == LINE_MORE) st = line_feed(&lb, '\n');
  char text[96] = "";
  char name[32];
  size_t len = 0;
  if (st == LINE_ERROR) {
    len = (size_t)snprintf(text, sizeof text, "!%s", error_name(lb.error, name, sizeof name));
  } else if (lb.len > 0) {  // console_poll() ignores a line of zero bytes
    Command cmd;
    uint8_t err = proto_parse(lb.buf, &cmd);
    if (err) {
      len = (size_t)snprintf(text, sizeof text, "!%s", error_name(err, name, sizeof name));
    } else {
      len = (size_t)snprintf(text, sizeof text, "%s", proto_command_name(cmd.id));
      int shown = cmd.id == CMD_US ? 2 : cmd.argc;  // US's default readings count is filled in
      for (int i = 0; i < shown; i++) len += (size_t)snprintf(text + len, sizeof text - len, " %d", cmd.arg[i]);
    }
  }
  if (len + 1 > cap) return -1;
  memcpy(out, text, len + 1);
  return (int)len;
}
