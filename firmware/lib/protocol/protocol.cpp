// protocol: parser and line assembly; see protocol.h and docs/protocol.md.
#include "protocol.h"
#include "hal.h"

// The command table, one row per command in the order of CommandId (protocol.h), rows one after another:
// the name (upper case, NUL-terminated), the least and the most arguments, then (lo, hi) of each argument as
// int8_t. SERVO's pulse range (0, 0 here) is the servo's own (servo_us_range below).
// NOTE: one byte stream walked from the start (no fixed-size rows: no multiplies, no index table).
static_assert(SONAR_MAX_READINGS <= 127 && MOVE_MAX_COUNT <= 127 && MOVE_FOOT_MAX <= 127 && MOVE_HEIGHT_MAX <= 127,
              "protocol: the argument ranges are kept as int8_t");
#define I8(v) (uint8_t)(int8_t)(v)
static const uint8_t commands[] PROGMEM = {
    'U', 'S', 0, 1, 2, 0, SONAR_COUNT - 1, 1, SONAR_MAX_READINGS,
    'M', 'O', 'V', 'E', 0, 6, 6, I8(-MOVE_FOOT_MAX), MOVE_FOOT_MAX, I8(-MOVE_FOOT_MAX), MOVE_FOOT_MAX,
    I8(-MOVE_FOOT_MAX), MOVE_FOOT_MAX, 0, MOVE_HEIGHT_MAX, 0, MOVE_HEIGHT_MAX, 1, MOVE_MAX_COUNT,
    'I', 'M', 'U', 0, 0, 0,
    'S', 'T', 'A', 'T', 'U', 'S', 0, 0, 0,
    'S', 'T', 'O', 'P', 0, 0, 0,
    'S', 'E', 'R', 'V', 'O', 0, 1, 2, 0, SERVO_COUNT - 1, 0, 0,
    'C', 'O', 'N', 'S', 'O', 'L', 'E', 0, 0, 1, 0, 1};
#undef I8
#define COMMAND_COUNT CMD_CONSOLE
static_assert(PROTO_MAX_ARGS >= 6, "protocol: MOVE's six arguments fit a Command");

static const uint16_t servo_us_range[SERVO_COUNT][2] PROGMEM = {
    {SERVO0_MIN_US, SERVO0_MAX_US}, {SERVO1_MIN_US, SERVO1_MAX_US},
    {SERVO2_MIN_US, SERVO2_MAX_US}, {SERVO3_MIN_US, SERVO3_MAX_US}};

static bool is_blank(char c) { return c == ' ' || c == '\t'; }
static bool is_sep(char c) { return c == ',' || c == '/'; }

// The row after a command's name: its argument counts and ranges.
static const uint8_t *skip_row(const uint8_t *args) { return args + 2 + 2 * pgm_read_byte(args + 1); }

const char *proto_command_name(uint8_t id) {
  static char name[8];
  if (id == CMD_NONE || id > COMMAND_COUNT) return "";
  const uint8_t *t = commands;
  for (uint8_t i = 1; i < id; i++) {
    while (pgm_read_byte(t++) != 0) {
    }
    t = skip_row(t);
  }
  for (uint8_t i = 0; (name[i] = (char)pgm_read_byte(t + i)) != 0; i++) {
  }
  return name;
}

// The grammar of docs/protocol.md ("Requests"), step by step; the SDK's protocol.parse_line follows the same steps.
// NOTE: the line is NUL-terminated (as line_feed leaves it); the end is its NUL, so no end pointer is compared.
uint8_t proto_parse(const char *line, Command *cmd) {
  const char *p = line;
  *cmd = Command();

  // 1. Blanks at either end are ignored (the trailing ones are taken into the last separator, below).
  while (is_blank(*p)) p++;
  if (!*p) return ERR_EMPTY_COMMAND;

  // 2. The word: the leading letters, ended by a separator, a blank or the end.
  const char *w = p;
  while ((uint8_t)((*p | 0x20) - 'a') < 26) p++;
  if (p == w) return is_sep(*p) ? ERR_EMPTY_COMMAND : ERR_UNKNOWN_COMMAND;  // ",", "/us" | "0,1", "+US"
  if (*p && !is_sep(*p) && !is_blank(*p)) return ERR_UNKNOWN_COMMAND;  // "USX1", "US0,1", "US;"
  // The name in the table, in any case: the word holds letters only, so c & 0xDF is its upper case, and the
  // byte after it (a separator, a blank or the NUL) matches no letter of a name.
  const uint8_t *t = commands;
  uint8_t id = 1;
  for (;;) {
    const char *q = w;
    bool same = true;
    for (uint8_t want; (want = pgm_read_byte(t++)) != 0;)
      if (same && (uint8_t)(*q++ & 0xDF) != want) same = false;  // NOTE: no read beyond the first mismatch
    if (same && q == p) break;
    t = skip_row(t);
    if (++id > COMMAND_COUNT) return ERR_UNKNOWN_COMMAND;
  }

  // 3. The fields: each one follows a separator, which is a ',' or '/' with any blanks around it, or a run
  // of blanks alone ("US,0,5", "us/0/5", "US 0 5", "US 0,5" and "US , 0 , 5" are the same). Two ',' or '/'
  // in a row hold an empty field; an empty field at the very end (a trailing separator) is dropped.
  // Each field is read as a number on the way: [+|-] digit{1,}, leading zeros allowed, magnitudes over 32767
  // saturated (always out of range), so a number of any length is a number. Its state: F_EMPTY nothing yet,
  // F_SIGN a sign only, F_NUMBER digits, F_BAD anything else. Failures are kept until the count is checked.
  enum { F_EMPTY, F_SIGN, F_NUMBER, F_BAD };
  uint8_t count = 0, state = F_NUMBER;
  bool bad = false;  // a field before the last one is not a number
  while (*p) {
    while (is_blank(*p)) p++;
    if (is_sep(*p)) {
      p++;
      while (is_blank(*p)) p++;
    }
    bad |= state != F_NUMBER;
    state = F_EMPTY;
    bool neg = false;
    uint16_t v = 0;
    for (char c; (c = *p) != 0 && !is_sep(c) && !is_blank(c); p++) {
      uint8_t d = (uint8_t)(c - '0');
      if (d <= 9 && state != F_BAD) {
        v = v > 3276 ? 32767 : (uint16_t)(v * 10 + d);
        if (v > 32767) v = 32767;
        state = F_NUMBER;
      } else if (state == F_EMPTY && (c == '+' || c == '-')) {
        neg = c == '-';
        state = F_SIGN;
      } else {
        state = F_BAD;
      }
    }
    if (count < PROTO_MAX_ARGS) cmd->arg[count] = neg ? (int16_t)-(int16_t)v : (int16_t)v;
    if (count < 255) count++;
  }
  if (state == F_EMPTY) count--;          // the empty field after a trailing separator
  else bad |= state != F_NUMBER;

  // 4. Check the whole line: count, then numbers, then ranges.
  if (count < pgm_read_byte(t) || count > pgm_read_byte(t + 1)) return ERR_BAD_ARGUMENT_COUNT;
  if (bad) return ERR_NOT_A_NUMBER;
  if (id == CMD_US && count < 2) cmd->arg[1] = 1;
  t += 2;
  for (uint8_t a = 0; a < count; a++, t += 2) {
    int16_t v = cmd->arg[a];
    int16_t lo = (int8_t)pgm_read_byte(t);
    int16_t hi = (int8_t)pgm_read_byte(t + 1);
    if (id == CMD_SERVO && a == 1) {
      lo = (int16_t)pgm_read_word(&servo_us_range[cmd->arg[0]][0]);
      hi = (int16_t)pgm_read_word(&servo_us_range[cmd->arg[0]][1]);
    }
    if (v < lo || v > hi) return ERR_OUT_OF_RANGE;
  }
  cmd->id = id;
  cmd->argc = count;
  return ERR_NONE;
}

// NOTE: out of line: inlined by LTO it made the firmware larger (a noinline sweep, docs/firmware.md).
__attribute__((noinline)) void line_reset(LineBuffer *lb) {
  lb->len = 0;
  lb->error = ERR_NONE;
}

// Bytes are kept as they come, one beyond LINE_MAX too (it may be the CR of a CR LF); the line is judged when
// its LF arrives: a CR right before the LF is the terminator's, any other byte counts, then the length wins over
// a bad byte.
uint8_t line_feed(LineBuffer *lb, uint8_t byte) {
  uint8_t n = lb->len;
  if (byte != '\n') {
    if (n > LINE_MAX) lb->error = ERR_LINE_TOO_LONG;  // and the byte is dropped: the line is discarded whole
    else lb->buf[lb->len++] = (char)byte;
    return LINE_MORE;
  }
  if (n && lb->buf[n - 1] == '\r') n--;
  if (n > LINE_MAX) {
    lb->error = ERR_LINE_TOO_LONG;
    n = LINE_MAX;
  }
  for (uint8_t i = 0; i < n && !lb->error; i++) {
    uint8_t c = (uint8_t)lb->buf[i];
    if ((c < 0x20 && c != '\t') || c > 0x7E) lb->error = ERR_BAD_CHARACTER;
  }
  lb->len = n;
  lb->buf[n] = 0;
  return lb->error ? LINE_ERROR : LINE_READY;  // the caller resets after using the line
}
