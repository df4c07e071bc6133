// Coverage-guided fuzz target (libFuzzer) for the command line path of firmware/lib/protocol: line_feed() then
// proto_parse(), exactly as the consoles and the REST server use them. Built with ASan and UBSan
// (tests/fuzz/Makefile), so an out-of-bounds access, undefined behaviour or a hang fails the run.
//
// The input is a byte stream that may hold several lines. Beyond "no crash", every finished line must:
//   - be at most LINE_MAX bytes, and end as a command, one of the errors docs/errors.csv lists, or (a line error)
//     line_too_long / bad_character;
//   - if it is a command, mean the same command again when written back in each of the separator spellings the
//     grammar makes equal (docs/protocol.md, "Requests"): "WORD,a,b", "word/a/b/", "WORD a b", " WORD , a , b ".
// proto_parse() is also given the raw input directly (every byte value, any length up to 255; a NUL ends it), in
// a heap buffer of exactly that size and its NUL, so that a read past its end is caught.
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <string>
#include <vector>
#include "protocol.h"

static void fail(const char *what, const std::string &line) {
  fprintf(stderr, "fuzz_parser: %s: [%s]\n", what, line.c_str());
  abort();
}

// proto_parse takes the line NUL-terminated, as line_feed leaves it: the text and its NUL in a heap buffer of
// exactly that size, so that ASan sees any read beyond. (A NUL inside the raw input ends the line there.)
static uint8_t parse_exact(const std::string &s, Command *cmd) {
  std::vector<char> heap(s.begin(), s.end());
  heap.push_back(0);
  heap.shrink_to_fit();
  return proto_parse(heap.data(), cmd);
}

// The command written back with sep between its fields (and lead/tail around the line).
static std::string spell(const Command &cmd, const char *lead, const char *sep, const char *tail, bool lower) {
  std::string s = lead;
  for (const char *p = proto_command_name(cmd.id); *p; p++) s += lower ? (char)(*p | 0x20) : *p;
  for (uint8_t i = 0; i < cmd.argc; i++) s += sep + std::to_string(cmd.arg[i]);
  return s + tail;
}

static void check_line(const LineBuffer &lb, uint8_t st) {
  std::string line(lb.buf, lb.len);
  if (lb.len > LINE_MAX) fail("line longer than LINE_MAX", line);
  if (st == LINE_ERROR) {
    if (lb.error != ERR_LINE_TOO_LONG && lb.error != ERR_BAD_CHARACTER) fail("unexpected line error", line);
    return;
  }
  Command cmd;
  uint8_t err = parse_exact(line, &cmd);
  if (err > ERROR_COUNT) fail("error code outside errors.csv", line);
  if (err) return;
  if (cmd.id == CMD_NONE || cmd.argc > PROTO_MAX_ARGS) fail("accepted without a command", line);
  static const char *const spellings[][4] = {
      {"", ",", "", ""}, {"", "/", "/", "l"}, {"", " ", "", ""}, {" \t", " , ", " ", ""}, {"", "\t/ ", ",", "l"}};
  for (const auto &sp : spellings) {
    std::string again = spell(cmd, sp[0], sp[1], sp[2], sp[3][0] == 'l');
    if (again.size() > LINE_MAX) continue;
    Command back;
    if (parse_exact(again, &back) != ERR_NONE) fail(("refused when written back as [" + again + "]").c_str(), line);
    if (back.id != cmd.id || back.argc != cmd.argc || memcmp(back.arg, cmd.arg, sizeof cmd.arg) != 0)
      fail(("another command when written back as [" + again + "]").c_str(), line);
  }
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  Command cmd;
  if (size <= 255) {
    std::string raw((const char *)data, size);
    uint8_t err = parse_exact(raw, &cmd);
    if (err > ERROR_COUNT) fail("error code outside errors.csv (raw)", raw);
  }
  LineBuffer lb;
  line_reset(&lb);
  for (size_t i = 0; i < size; i++) {
    uint8_t st = line_feed(&lb, data[i]);
    if (st == LINE_MORE) continue;
    check_line(lb, st);
    line_reset(&lb);
  }
  uint8_t st = line_feed(&lb, '\n');  // the last line, as if its terminator came
  check_line(lb, st);
  return 0;
}
