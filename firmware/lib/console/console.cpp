// console: see console.h.
#include "console.h"
#include "hal.h"

static Console *sink_console;

static void flush(Reply *r) {
  if (r->len && sink_console) sink_console->write((const uint8_t *)r->buf, r->len);
  r->len = 0;
}

// NOTE: noinline: LTO copied it into both calls (6 B more flash).
void __attribute__((noinline)) console_init(Console *c, uint8_t origin, int16_t (*read)(void), void (*write)(const uint8_t *, uint16_t)) {
  c->origin = origin;
  c->read = read;
  c->write = write;
  HAL_ZERO_AGAIN(line_reset(&c->line);)
}

static void finish(Console *c, Reply *r) {
  reply_char(r, '\n');
  sink_console = c;
  flush(r);
}

void console_poll(Console *c, ExecFn exec, uint8_t max_bytes) {
  while (max_bytes--) {
    int16_t b = c->read();
    if (b < 0) return;
    uint8_t st = line_feed(&c->line, (uint8_t)b);
    if (st == LINE_MORE) continue;
    if (st == LINE_READY && c->line.len == 0) {  // an empty line: ignored
      line_reset(&c->line);
      continue;
    }
    char buf[CONSOLE_CHUNK];
    Reply r;
    reply_init(&r, buf, sizeof buf);
    r.flush = flush;
    sink_console = c;
    uint16_t status = exec(c->origin, &c->line, st, &r);
    line_reset(&c->line);
    if (status != EXEC_DEFERRED) finish(c, &r);
    return;
  }
}

void console_send(Console *c, void (*fill)(Reply *r)) {
  char buf[CONSOLE_CHUNK];
  Reply r;
  reply_init(&r, buf, sizeof buf);
  r.flush = flush;
  sink_console = c;
  fill(&r);
  finish(c, &r);
}
