// protocol: parser and line assembly; see protocol.h and docs/protocol.md.
#include "protocol.h"
#include "hal.h"

struct CommandSpec {
  char name[8];
  uint8_t min_args, max_args;
};

static const CommandSpec specs[] PROGMEM = {
    {"US", 1, 2}, {"MOVE", 6, 6}, {"IMU", 0, 0}, {"STATUS", 0, 0},
    {"STOP", 0, 0}, {"SERVO", 1, 2}, {"CONSOLE", 0, 1}};
#define SPEC_COUNT (sizeof specs / sizeof specs[0])

// Argument ranges per command (lo, hi), in the order of specs; SERVO's pulse range is checked per servo below.
// NOTE: int8_t (every range but the pulse fits, checked below): half the table and shorter loads.
static_assert(SONAR_MAX_READINGS <= 127 && MOVE_MAX_COUNT <= 127 && MOVE_FOOT_MAX <= 127 && MOVE_HEIGHT_MAX <= 127,
              "protocol: the argument ranges are kept as int8_t");
static const int8_t ranges[][2] PROGMEM = {
    /* US */ {0, SONAR_COUNT - 1}, {1, SONAR_MAX_READINGS},
    /* MOVE */ {-MOVE_FOOT_MAX, MOVE_FOOT_MAX}, {-MOVE_FOOT_MAX, MOVE_FOOT_MAX}, {-MOVE_FOOT_MAX, MOVE_FOOT_MAX},
    {0, MOVE_HEIGHT_MAX}, {0, MOVE_HEIGHT_MAX}, {1, MOVE_MAX_COUNT},
    /* SERVO */ {0, SERVO_COUNT - 1}, {0, 0},
    /* CONSOLE */ {0, 1}};
static const uint8_t range_first[] PROGMEM = {0, 2, 0, 0, 0, 8, 10};

static const uint16_t servo_us_range[SERVO_COUNT][2] PROGMEM = {
    {SERVO0_MIN_US, SERVO0_MAX_US}, {SERVO1_MIN_US, SERVO1_MAX_US},
    {SERVO2_MIN_US, SERVO2_MAX_US}, {SERVO3_MIN_US, SERVO3_MAX_US}};

static bool is_blank(char c) { return c == ' ' || c == '\t'; }
static bool is_sep(char c) { return c == ',' || c == '/'; }
static char upper(char c) { return (c >= 'a' && c <= 'z') ? (char)(c - 'a' + 'A') : c; }

const char *proto_command_name(uint8_t id) {
  static char name[8];
  if (id == CMD_NONE || id > SPEC_COUNT) return "";
  for (uint8_t i = 0; i < sizeof name; i++) name[i] = (char)pgm_read_byte(&specs[id - 1].name[i]);
  return name;
}

// Finds the command whose name equals word[0..n) in any case; CMD_NONE if none does.
static uint8_t lookup(const char *word, uint8_t n) {
  for (uint8_t id = 0; id < SPEC_COUNT; id++) {
    uint8_t i = 0;
    for (; i < n; i++) {
      char want = (char)pgm_read_byte(&specs[id].name[i]);
      if (want == 0 || upper(word[i]) != want) break;
    }
    if (i == n && pgm_read_byte(&specs[id].name[n]) == 0) return (uint8_t)(id + 1);
  }
  return CMD_NONE;
}

// [+|-] digit{1,} in s[0..n), nothing else; leading zeros are allowed and magnitudes over 32767 saturate
// (always out of range), so a number of any length is a number.
// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
static __attribute__((noinline)) bool parse_int(const char *s, uint8_t n, int16_t *out) {
  bool neg = n && *s == '-';
  if (n && (*s == '+' || *s == '-')) {
    s++;
    n--;
  }
  if (n < 1) return false;
  uint16_t v = 0;
  while (n--) {
    uint8_t d = (uint8_t)(*s++ - '0');
    if (d > 9) return false;
    v = v > 3276 ? 32767 : (uint16_t)(v * 10 + d);
    if (v > 32767) v = 32767;
  }
  *out = neg ? (int16_t)-(int16_t)v : (int16_t)v;
  return true;
}

// The grammar of docs/protocol.md ("Requests"), step by step; the SDK's protocol.parse_line follows the same steps.
uint8_t proto_parse(const char *line, uint8_t len, Command *cmd) {
  const char *p = line, *end = line + len;
  *cmd = Command();

  // 1. Blanks at either end are ignored (the trailing ones are taken into the last separator, below).
  while (p < end && is_blank(*p)) p++;
  if (p == end) return ERR_EMPTY_COMMAND;

  // 2. The word: the leading letters, ended by a separator, a blank or the end.
  const char *w = p;
  while (p < end && ((*p | 0x20) >= 'a' && (*p | 0x20) <= 'z')) p++;
  if (p == w) return is_sep(*p) ? ERR_EMPTY_COMMAND : ERR_UNKNOWN_COMMAND;  // ",", "/us" | "0,1", "+US"
  if (p < end && !is_sep(*p) && !is_blank(*p)) return ERR_UNKNOWN_COMMAND;  // "USX1", "US0,1", "US;"
  uint8_t id = lookup(w, (uint8_t)(p - w));
  if (id == CMD_NONE) return ERR_UNKNOWN_COMMAND;

  // 3. The fields: each one follows a separator, which is a ',' or '/' with any blanks around it, or a run
  // of blanks alone ("US,0,5", "us/0/5", "US 0 5", "US 0,5" and "US , 0 , 5" are the same). Two ',' or '/'
  // in a row hold an empty field; an empty field at the very end (a trailing separator) is dropped.
  // Numbers are parsed on the way, their failures kept until the count is checked.
  uint8_t count = 0, bad = 0;  // bad: bit i = field i is not a number
  bool last_empty = false;
  while (p < end) {
    while (p < end && is_blank(*p)) p++;
    if (p < end && is_sep(*p)) {
      p++;
      while (p < end && is_blank(*p)) p++;
    }
    const char *f = p;
    while (p < end && !is_sep(*p) && !is_blank(*p)) p++;
    last_empty = f == p;
    if (count < PROTO_MAX_ARGS && !parse_int(f, (uint8_t)(p - f), &cmd->arg[count])) bad |= (uint8_t)(1u << count);
    if (count < 255) count++;
  }
  if (last_empty) {
    count--;
    if (count < PROTO_MAX_ARGS) bad &= (uint8_t)~(1u << count);
  }

  // 3. Check the whole line: count, then numbers, then ranges.
  const CommandSpec *spec = &specs[id - 1];
  if (count < pgm_read_byte(&spec->min_args) || count > pgm_read_byte(&spec->max_args))
    return ERR_BAD_ARGUMENT_COUNT;
  if (bad) return ERR_NOT_A_NUMBER;
  if (id == CMD_US && count < 2) cmd->arg[1] = 1;
  uint8_t first = pgm_read_byte(&range_first[id - 1]);
  for (uint8_t a = 0; a < count; a++) {
    int16_t v = cmd->arg[a];
    int16_t lo = (int8_t)pgm_read_byte(&ranges[first + a][0]);
    int16_t hi = (int8_t)pgm_read_byte(&ranges[first + a][1]);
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
