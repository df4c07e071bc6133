// reply: see reply.h.
#include "reply.h"
#include "config.h"
#include "error_codes.h"
#include "hal.h"

// Words printed by '@' in a format: fixed words first, then the error names (code + WORD_ERRORS - 1).
#define X_NAME(code, NAME, name, http) #name "\0"
static const char words[] PROGMEM =
    "false\0true\0idle\0moving\0unknown\0power\0external\0brownout\0watchdog\0jtag\0usb\0"
    ERROR_TABLE(X_NAME);
#undef X_NAME
enum { W_FALSE, W_TRUE, W_IDLE, W_MOVING, W_UNKNOWN, W_POWER, W_EXTERNAL, W_BROWNOUT, W_WATCHDOG, W_JTAG,
       W_USB, WORD_ERRORS };
#define X_HTTP(code, NAME, name, http) http,
static const uint16_t error_status[] PROGMEM = {ERROR_TABLE(X_HTTP)};
#undef X_HTTP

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

// Digits by repeated subtraction of powers of ten: no 32-bit division on the AVR.
static const uint32_t pow10[] PROGMEM = {1000000000UL, 100000000UL, 10000000UL, 1000000UL, 100000UL,
                                         10000UL,      1000UL,      100UL,      10UL,      1UL};

void reply_uint(Reply *r, uint32_t u) {
  bool started = false;
  for (uint8_t i = 0; i < 10; i++) {
    uint32_t p = pgm_read_dword(&pow10[i]);
    char d = '0';
    while (u >= p) {
      u -= p;
      d++;
    }
    if (d != '0' || started || i == 9) {
      reply_char(r, d);
      started = true;
    }
  }
}

void reply_int(Reply *r, int32_t v) {
  uint32_t u = (uint32_t)v;
  if (v < 0) {
    reply_char(r, '-');
    u = (uint32_t)0 - u;
  }
  reply_uint(r, u);
}

static uint8_t reset_word(uint8_t f) {
  // NOTE: the watchdog wins (several flags may be set); no flag at all: the bootloader cleared them.
  if (f & HAL_RESET_WATCHDOG) return W_WATCHDOG;
  if (f & HAL_RESET_BROWNOUT) return W_BROWNOUT;
  if (f & HAL_RESET_JTAG) return W_JTAG;
  if (f & HAL_RESET_USB) return W_USB;
  if (f & HAL_RESET_EXTERNAL) return W_EXTERNAL;
  if (f & HAL_RESET_POWER) return W_POWER;
  return W_UNKNOWN;
}

enum { C_U8 = 1, C_I16, C_U16, C_U32, C_BOOL, C_GAIT, C_RESET, C_ERROR };

void reply_fmt(Reply *r, const char *fmt, const void *rec) {
  const uint8_t *p = (const uint8_t *)rec;
  for (uint8_t c; (c = pgm_read_byte(fmt)) != 0; fmt++) {
    if (c > C_ERROR) {
      reply_char(r, (char)c);
      continue;
    }
    uint32_t v = *p++;  // little-endian, as the record
    if (c == C_I16 || c == C_U16 || c == C_U32) v |= (uint16_t)(*p++ << 8);
    if (c == C_U32) {
      v |= (uint32_t)p[0] << 16 | (uint32_t)p[1] << 24;
      p += 2;
    }
    if (c == C_I16) {
      reply_int(r, (int16_t)v);
    } else if (c <= C_U32) {
      reply_uint(r, v);
    } else {
      uint8_t w = c == C_BOOL ? (uint8_t)(W_FALSE + (v != 0))
                : c == C_GAIT ? (uint8_t)(W_IDLE + (v != 0))
                : c == C_RESET ? reset_word((uint8_t)v)
                : v >= 1 && v <= ERROR_COUNT ? (uint8_t)(WORD_ERRORS - 1 + v) : (uint8_t)W_UNKNOWN;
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
  return pgm_read_word(&error_status[code - 1]);
}

// The small records of the replies below. NOTE: static, so that those functions need no stack frame (about
// 30 B of flash each); reply_fmt reads it before anything could format another reply (no ISR formats one).
static uint8_t rec[3];

void reply_error(Reply *r, uint8_t code) {
  rec[0] = rec[1] = code;
  reply_fmt(r, PSTR("{\"err\":" F_U8 ",\"name\":\"" F_ERROR "\"}"), rec);
}

void reply_header(Reply *r, uint16_t status) {
  rec[0] = (uint8_t)status;
  rec[1] = (uint8_t)(status >> 8);
  reply_fmt(r, PSTR("Status: " F_U16 "\r\nContent-Type: application/json\r\n\r\n"), rec);
}

void reply_us(Reply *r, uint8_t sensor, const int16_t *mm, uint8_t n) {
  rec[0] = sensor;
  reply_fmt(r, PSTR("{\"us\":" F_U8 ",\"mm\":["), rec);
  for (uint8_t i = 0; i < n; i++) {
    if (i) reply_char(r, ',');
    if (mm[i] < 0) reply_pstr(r, PSTR("null"));
    else reply_int(r, mm[i]);
  }
  reply_pstr(r, PSTR("]}"));
}

void reply_move(Reply *r, const GaitResult *g) {
  reply_fmt(r, PSTR("{\"move\":" F_U8 ",\"done\":" F_U8 ",\"ms\":" F_U32), g);
  reply_pstr(r, g->stopped ? PSTR(",\"stopped\":true}") : PSTR("}"));
}

void reply_servo(Reply *r, uint8_t servo, uint16_t us) {
  rec[0] = servo;
  rec[1] = (uint8_t)us;  // little-endian, as reply_fmt reads it
  rec[2] = (uint8_t)(us >> 8);
  reply_fmt(r, PSTR("{\"servo\":" F_U8 ",\"us\":" F_U16 "}"), rec);
}

void reply_console(Reply *r, uint8_t stored, uint8_t active) {
  rec[0] = stored;
  rec[1] = active;
  reply_fmt(r, PSTR("{\"console\":" F_U8 ",\"active\":" F_U8 "}"), rec);
}

void reply_stop(Reply *r, bool was_moving) {
  rec[0] = was_moving;
  reply_fmt(r, PSTR("{\"stop\":true,\"was\":\"" F_GAIT "\"}"), rec);
}

void reply_imu(Reply *r, const ImuReading *m) {
  reply_fmt(r, PSTR("{\"ax_mg\":" F_I16 ",\"ay_mg\":" F_I16 ",\"az_mg\":" F_I16 ",\"gx_cdps\":" F_I16
                    ",\"gy_cdps\":" F_I16 ",\"gz_cdps\":" F_I16 ",\"temp_cC\":" F_I16 ",\"yaw_cdeg\":" F_I16 "}"),
            m);
}

void reply_status(Reply *r, const StatusData *s) {
  reply_fmt(r, PSTR("{\"fw\":\"" FW_VERSION "\",\"up_ms\":" F_U32 ",\"reset\":\"" F_RESET "\",\"ram_free\":" F_U16
                    ",\"gait\":\"" F_GAIT "\",\"servo_us\":[" F_U16 "," F_U16 "," F_U16 "," F_U16 "],\"link\":{\"up\":" F_BOOL
                    ",\"rx\":" F_U32 ",\"tx\":" F_U32 ",\"crc\":" F_U32 ",\"retry\":" F_U32 ",\"restart\":" F_U32
                    "},\"err\":" F_U8 "}"),
            s);
}
