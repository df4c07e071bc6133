// reply: JSON replies into a bounded buffer (one object per reply, no spaces, keys in the order of
// docs/protocol.md) and the numbered errors of docs/errors.csv.
#pragma once
#include <stdint.h>
#include <stdbool.h>
#include "gait.h"
#include "imu.h"

struct Reply;
struct Reply {
  char *buf;
  uint16_t cap;
  uint16_t len;
  bool overflow;   // something did not fit (the reply is then cut; callers size buffers to fit)
  void (*flush)(Reply *r);  // optional: called when buf is full; it sends buf and sets len = 0
};

void reply_init(Reply *r, char *buf, uint16_t cap);
void reply_char(Reply *r, char c);
void reply_str(Reply *r, const char *s);    // RAM string
void reply_pstr(Reply *r, const char *s);   // flash string (PSTR), as it is
void reply_int(Reply *r, int32_t v);
void reply_uint(Reply *r, uint32_t v);
// The one formatter: fmt is in flash; each field marker below prints the next field of the record rec,
// whose fields follow one another in that order without padding (REPLY_RECORD). Little-endian, as the
// AVR and the hosts the native tests run on.
#define F_U8 "\x01"     // uint8_t, decimal
#define F_I16 "\x02"    // int16_t
#define F_U16 "\x03"    // uint16_t
#define F_U32 "\x04"    // uint32_t
#define F_BOOL "\x05"   // bool: false / true
#define F_GAIT "\x06"   // bool: idle / moving
#define F_RESET "\x07"  // uint8_t MCUSR flags: the reset cause's name
#define F_ERROR "\x08"  // uint8_t error code: its name ("unknown" if none)
// and three markers that stand for the two characters around a JSON key (one byte of flash each instead of two):
#define J_FIRST "\x10"  // {"  before the first key
#define J_NEXT "\x0e"   // ,"  before every other key
#define J_IS "\x0f"     // ":  after a key
#define REPLY_RECORD __attribute__((packed))
void reply_fmt(Reply *r, const char *fmt, const void *rec);

const char *error_name(uint8_t code, char *out, uint8_t cap);  // copies the name; "" if unknown
uint16_t error_http(uint8_t code);                             // 400 for an unknown code
void reply_error(Reply *r, uint8_t code);                      // {"err":N,"name":"..."}
// CGI-style header block for REST: "Status: NNN\r\nContent-Type: application/json\r\n\r\n".
void reply_header(Reply *r, uint16_t status);

void reply_us(Reply *r, uint8_t sensor, const int16_t *mm, uint8_t n);  // mm < 0: null
void reply_move(Reply *r, const GaitResult *g);
void reply_servo(Reply *r, uint8_t servo, uint16_t us);
void reply_console(Reply *r, uint8_t stored, uint8_t active);
void reply_stop(Reply *r, bool was_moving);

void reply_imu(Reply *r, const ImuReading *m);

struct REPLY_RECORD StatusData {
  uint32_t up_ms;
  uint8_t reset_flags;    // hal_reset_flags()
  uint16_t ram_free;
  bool moving;
  uint16_t servo_us[4];
  bool link_up;
  uint32_t rx, tx, crc, retry, restart;
  uint8_t err;            // last error code, 0 none
};
void reply_status(Reply *r, const StatusData *s);
