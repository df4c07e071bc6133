// rest_server: see rest_server.h.
#include "rest_server.h"
#include "config.h"
#include "hal.h"
#include "bridge.h"

static bool listening;
static bool backoff;  // a start-up failed or the listen was refused: wait until next_start_ms
static uint16_t next_start_ms;  // NOTE: compared signed: at most BRIDGE_RESTART_BACKOFF_MS ahead
// NOTE: 16-bit, as every span measured from them stays far below 65 s; a wrapped one at worst waits
// one more poll or keepalive period.
static uint16_t last_accept_ms, client_since_ms, keepalive_ms;
// NOTE: a socket id is one byte (0..255, all valid), so "none" is a flag of its own: one byte to test, not two.
static bool have_client, have_move;
static uint8_t client;        // being read (while have_client)
static uint8_t move_client;   // waiting for a deferred reply (while have_move)
static LineBuffer line;
static char out[REST_REPLY_MAX];

void rest_init(void) {
  HAL_ZERO_AGAIN(listening = false; have_client = have_move = false; backoff = false;)
}

bool rest_listening(void) { return listening && bridge_up(); }

// NOTE: out of line: inlined by LTO it made the firmware larger (a noinline sweep, docs/firmware.md).
static __attribute__((noinline)) void drop_clients(void) {
  listening = false;
  have_client = false;
  have_move = false;
}

// "Status: NNN\r\nContent-Type: application/json\r\n\r\n" always has this length (3-digit status).
#define HEADER_LEN 47

// Executes the finished line of the current client and answers it: the body is formatted behind
// room for the header, which is written in front once the status is known.
static void answer(uint8_t state) {
  uint8_t id = client;
  have_client = false;
  Reply r;
  reply_init(&r, out + HEADER_LEN, sizeof out - HEADER_LEN);
  uint16_t status = rest_exec(ORIGIN_REST, &line, state, &r);
  uint16_t len = (uint16_t)(HEADER_LEN + r.len);
  reply_init(&r, out, HEADER_LEN);
  reply_header(&r, status == EXEC_DEFERRED ? 200 : status);
  if (status == EXEC_DEFERRED) {
    if (bridge_write(id, out, len)) {
      move_client = id;
      have_move = true;
      keepalive_ms = (uint16_t)hal_millis();
    }
    return;
  }
  if (bridge_write(id, out, len)) bridge_close(id);
}

static void serve_deferred(void) {
  if (!have_move) return;
  Reply r;
  reply_init(&r, out, sizeof out);
  if (rest_deferred(&r)) {
    have_move = false;
    if (bridge_write(move_client, r.buf, r.len)) bridge_close(move_client);
    return;
  }
  uint16_t now = (uint16_t)hal_millis();
  if ((uint16_t)(now - keepalive_ms) >= BRIDGE_KEEPALIVE_MS) {
    keepalive_ms = now;
    if (!bridge_write(move_client, " ", 1)) have_move = false;
  }
}

static void serve_client(void) {
  uint8_t buf[BRIDGE_RX_MAX];
  int16_t n = bridge_read(client, buf, sizeof buf);
  if (n < 0) return;
  for (int16_t i = 0; i < n; i++) {
    uint8_t st = line_feed(&line, buf[i]);
    if (st != LINE_MORE) {
      answer(st);  // NOTE: bytes after the line end are ignored; one request per connection
      return;
    }
  }
  if (n == 0) {
    if (bridge_connected(client) == 0 ||
        (uint16_t)((uint16_t)hal_millis() - client_since_ms) >= BRIDGE_CLIENT_TIMEOUT_MS) {
      bridge_close(client);  // gone, or never sent its line
      have_client = false;
    }
  }
}

void rest_poll(void) {
  uint16_t now = (uint16_t)hal_millis();
  if (!bridge_up()) {
    drop_clients();
    if (backoff && (int16_t)(now - next_start_ms) < 0) return;
    backoff = false;
    if (!bridge_start()) {
      backoff = true;
      next_start_ms = (uint16_t)(hal_millis() + BRIDGE_RESTART_BACKOFF_MS);
      return;
    }
  }
  if (!listening) {
    listening = bridge_listen(BRIDGE_PORT);
    if (!listening) {
      bridge_down();  // the bridge refused: start it afresh
      backoff = true;
      next_start_ms = (uint16_t)(hal_millis() + BRIDGE_RESTART_BACKOFF_MS);
      return;
    }
  }
  serve_deferred();
  if (have_client) {
    serve_client();
  } else if ((uint16_t)(now - last_accept_ms) >= BRIDGE_POLL_MS) {
    last_accept_ms = now;
    int16_t id = bridge_accept();
    if (id >= 0) {
      client = (uint8_t)id;
      have_client = true;
      client_since_ms = (uint16_t)hal_millis();
      line_reset(&line);
    }
  }
  if (!bridge_up()) drop_clients();
}
