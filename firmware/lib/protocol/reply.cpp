// reply: see reply.h.
#include "reply.h"
#include "config.h"
#include "error_codes.h"
#include "hal.h"

// Words printed by '@' in a format: fixed words first, then the error names (code + WORD_ERRORS - 1).
#define X_NAME(code, NAME, name, http) #name "\0"
static const char words[] PROGMEM =
    "false\0true\0idle\0moving\0watchdog\0brownout\0jtag\0usb\0external\0power\0unknown\0"
    ERROR_TABLE(X_NAME);
#undef X_NAME
// NOTE: the reset causes in the order they win (reset_word), "unknown" after them.
enum { W_FALSE, W_TRUE, W_IDLE, W_MOVING, W_WATCHDOG, W_BROWNOUT, W_JTAG, W_USB, W_EXTERNAL, W_POWER, W_UNKNOWN,
       WORD_ERRORS };
// HTTP status of each error, less 400 (every one is a 4xx: one byte each).
#define X_HTTP(code, NAME, name, http) http - 400,
static const uint8_t error_status[] PROGMEM = {ERROR_TABLE(X_HTTP)};
#undef X_HTTP
#define X_CHECK(code, NAME, name, http) static_assert(http >= 400 && http < 500, "errors.csv: a 4xx status");
ERROR_TABLE(X_CHECK)
#undef X_CHECK

static const char *word(uint8_t n) {
  const char *p = words;
  while (n--)
    while (pgm_read_byte(p++) != 0) {
    }
  return p;
}

// NOTE: noinline: LTO copied it into every caller (30 B more flash).
void __attribute__((noinline)) reply_init(Reply *r, char *buf, uint16_t cap) {
  r->buf = buf;
  r->cap = cap;
  r->len = 0;
  r->overflow = false;
  r->flush = 0;
}

void reply_char(Reply *r, char c) {
  if (r->len >= r->cap && r->flush) r->flush(r);
  if (r->len < r->cap) r->buf[r->len++] = c;
  else r->overflow = true;
}

void reply_str(Reply *r, const char *s) {
  while (*s) reply_char(r, *s++);
}

void reply_pstr(Reply *r, const char *s) {
  for (char c; (c = (char)pgm_read_byte(s)) != 0; s++) reply_char(r, c);
}

// u / 10 in place, bit by bit (shift and subtract: no libgcc division); returns the remainder. The quotient's
// bits go into the low end of u as its high bits move out into the remainder.
static uint8_t divmod10(uint32_t *u) {
  uint32_t v = *u;
  uint8_t rem = 0;
  for (uint8_t i = 0; i < 32; i++) {
    rem = (uint8_t)(rem << 1 | ((int32_t)v < 0));
    v <<= 1;
    if (rem >= 10) {
      rem = (uint8_t)(rem - 10);
      v |= 1;
    }
  }
  *u = v;
  return rem;
}

// The last digit is known first: the higher ones are printed by the recursion before it (at most 10 deep).
void reply_uint(Reply *r, uint32_t u) {
  HAL_SAVE_ALL();  // NOTE: -8 B (hal.h); 20 B of stack a digit instead of 9, at most 200 B for ten digits
  uint8_t d = divmod10(&u);
  if (u) reply_uint(r, u);
  reply_char(r, (char)('0' + d));
}

void reply_int(Reply *r, int32_t v) {
  uint32_t u = (uint32_t)v;
  if (v < 0) {
    reply_char(r, '-');
    u = (uint32_t)0 - u;
  }
  reply_uint(r, u);
}

// The reset cause's word: the first flag set in this order (several may be set; no flag at all: the
// bootloader cleared them, "unknown").
static const uint8_t reset_bits[] PROGMEM = {HAL_RESET_WATCHDOG, HAL_RESET_BROWNOUT, HAL_RESET_JTAG, HAL_RESET_USB,
                                             HAL_RESET_EXTERNAL, HAL_RESET_POWER};
static_assert(sizeof reset_bits == W_UNKNOWN - W_WATCHDOG, "reply: one word per reset flag, in reset_bits' order");
static uint8_t reset_word(uint8_t f) {
  uint8_t w = W_WATCHDOG;
  for (const uint8_t *b = reset_bits; w < W_UNKNOWN && !(f & pgm_read_byte(b)); b++) w++;
  return w;
}

enum { C_U8 = 1, C_I16, C_U16, C_U32, C_BOOL, C_GAIT, C_RESET, C_ERROR, C_NEXT = 0x0E, C_IS, C_FIRST };
static_assert(J_NEXT[0] == C_NEXT && J_IS[0] == C_IS && J_FIRST[0] == C_FIRST, "reply.h: the key markers");
static const char key_marks[] PROGMEM = ",\"\":{\"";  // what C_NEXT, C_IS, C_FIRST stand for

void reply_fmt(Reply *r, const char *fmt, const void *rec) {
  const uint8_t *p = (const uint8_t *)rec;
  for (uint8_t c; (c = pgm_read_byte(fmt)) != 0; fmt++) {
    if (c > C_ERROR) {
      if (c >= C_NEXT && c <= C_FIRST) {
        const char *m = &key_marks[2 * (c - C_NEXT)];
        reply_char(r, (char)pgm_read_byte(m));
        c = pgm_read_byte(m + 1);
      }
      reply_char(r, (char)c);
      continue;
    }
    // The field: 1, 2 or 4 bytes, little-endian as the record, read from its last byte down.
    uint8_t n = c == C_U32 ? 4 : c == C_I16 || c == C_U16 ? 2 : 1;
    p += n;
    uint32_t v = 0;
    for (uint8_t i = 1; i <= n; i++) v = v << 8 | p[-i];
    if (c == C_I16) {
      reply_int(r, (int16_t)v);
    } else if (c <= C_U32) {
      reply_uint(r, v);
    } else {
      uint8_t b = (uint8_t)v;  // the word fields are one byte
      uint8_t w = c == C_BOOL ? (uint8_t)(W_FALSE + (b != 0))
                : c == C_GAIT ? (uint8_t)(W_IDLE + (b != 0))
                : c == C_RESET ? reset_word(b)
                : b >= 1 && b <= ERROR_COUNT ? (uint8_t)(WORD_ERRORS - 1 + b) : (uint8_t)W_UNKNOWN;
      reply_pstr(r, word(w));
    }
  }
}

const char *error_name(uint8_t code, char *out, uint8_t cap) {
  out[0] = 0;
  if (code < 1 || code > ERROR_COUNT || cap == 0) return out;
  const char *p = word((uint8_t)(WORD_ERRORS - 1 + code));
  uint8_t i = 0;
  for (char ch; (ch = (char)pgm_read_byte(p + i)) != 0 && i + 1 < cap; i++) out[i] = ch;
  out[i] = 0;
  return out;
}

uint16_t error_http(uint8_t code) {
  if (code < 1 || code > ERROR_COUNT) return 400;
  return (uint16_t)(400 + pgm_read_byte(&error_status[code - 1]));
}

// The small records of the replies below. NOTE: static, so that those functions need no stack frame (about
// 30 B of flash each); reply_fmt reads it before anything could format another reply (no ISR formats one).
static uint8_t rec[3];

void reply_error(Reply *r, uint8_t code) {
  rec[0] = rec[1] = code;
  reply_fmt(r, PSTR(J_FIRST "err" J_IS F_U8 J_NEXT "name" J_IS "\"" F_ERROR "\"}"), rec);
}

void reply_header(Reply *r, uint16_t status) {
  rec[0] = (uint8_t)status;
  rec[1] = (uint8_t)(status >> 8);
  reply_fmt(r, PSTR("Status: " F_U16 "\r\nContent-Type: application/json\r\n\r\n"), rec);
}

void reply_us(Reply *r, uint8_t sensor, const int16_t *mm, uint8_t n) {
  rec[0] = sensor;
  reply_fmt(r, PSTR(J_FIRST "us" J_IS F_U8 J_NEXT "mm" J_IS "["), rec);
  for (uint8_t i = 0; i < n; i++) {
    if (i) reply_char(r, ',');
    if (mm[i] < 0) reply_pstr(r, PSTR("null"));
    else reply_int(r, mm[i]);
  }
  reply_pstr(r, PSTR("]}"));
}

void reply_move(Reply *r, const GaitResult *g) {
  reply_fmt(r, PSTR(J_FIRST "move" J_IS F_U8 J_NEXT "done" J_IS F_U8 J_NEXT "ms" J_IS F_U32), g);
  reply_fmt(r, g->stopped ? PSTR(J_NEXT "stopped" J_IS "true}") : PSTR("}"), g);  // no fields: key markers only
}

void reply_servo(Reply *r, uint8_t servo, uint16_t us) {
  rec[0] = servo;
  rec[1] = (uint8_t)us;  // little-endian, as reply_fmt reads it
  rec[2] = (uint8_t)(us >> 8);
  reply_fmt(r, PSTR(J_FIRST "servo" J_IS F_U8 J_NEXT "us" J_IS F_U16 "}"), rec);
}

void reply_console(Reply *r, uint8_t stored, uint8_t active) {
  rec[0] = stored;
  rec[1] = active;
  reply_fmt(r, PSTR(J_FIRST "console" J_IS F_U8 J_NEXT "active" J_IS F_U8 "}"), rec);
}

void reply_stop(Reply *r, bool was_moving) {
  rec[0] = was_moving;
  reply_fmt(r, PSTR(J_FIRST "stop" J_IS "true" J_NEXT "was" J_IS "\"" F_GAIT "\"}"), rec);
}

void reply_imu(Reply *r, const ImuReading *m) {
  reply_fmt(r, PSTR(J_FIRST "ax_mg" J_IS F_I16 J_NEXT "ay_mg" J_IS F_I16 J_NEXT "az_mg" J_IS F_I16 J_NEXT "gx_cdps" J_IS
                    F_I16 J_NEXT "gy_cdps" J_IS F_I16 J_NEXT "gz_cdps" J_IS F_I16 J_NEXT "temp_cC" J_IS F_I16
                    J_NEXT "yaw_cdeg" J_IS F_I16 "}"),
            m);
}

void reply_status(Reply *r, const StatusData *s) {
  // NOTE: the first key as it is on the wire, not in key markers: the SDK's deploy finds the firmware's version
  // in the image by this text (deploy/commands.py, firmware_version).
  reply_fmt(r, PSTR("{\"fw\":\"" FW_VERSION "\"" J_NEXT "up_ms" J_IS F_U32 J_NEXT "reset" J_IS "\"" F_RESET "\""
                    J_NEXT "ram_free" J_IS F_U16 J_NEXT "gait" J_IS "\"" F_GAIT "\"" J_NEXT "servo_us" J_IS "[" F_U16 ","
                    F_U16 "," F_U16 "," F_U16 "]" J_NEXT "link" J_IS J_FIRST "up" J_IS F_BOOL J_NEXT "rx" J_IS F_U32
                    J_NEXT "tx" J_IS F_U32 J_NEXT "crc" J_IS F_U32 J_NEXT "retry" J_IS F_U32 J_NEXT "restart" J_IS F_U32
                    "}" J_NEXT "err" J_IS F_U8 "}"),
            s);
}
