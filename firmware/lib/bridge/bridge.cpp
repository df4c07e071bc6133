// bridge: see bridge.h; the protocol itself is in docs/bridge.md, what this side does in docs/firmware.md.
#include "bridge.h"
#include "config.h"
#include "hal.h"
#ifdef __AVR__
#include <util/crc16.h>
#endif

static BridgeStats stats;

// NOTE: out of line: each inlined 32-bit increment costs about 30 B of flash, this call 6.
static void __attribute__((noinline)) bump(uint32_t *counter) { *counter = *counter + 1; }
static uint8_t index_;
static bool up;
static bool started_once;
static void (*idle_fn)(void);

uint16_t bridge_crc_update(uint16_t crc, uint8_t byte) {
#ifdef __AVR__
  return _crc_ccitt_update(crc, byte);
#else
  // Same formula as avr-libc's _crc_ccitt_update (reflected 0x1021, no final XOR).
  byte ^= (uint8_t)(crc & 0xFF);
  byte ^= (uint8_t)(byte << 4);
  return (uint16_t)((((uint16_t)byte << 8) | (crc >> 8)) ^ (uint8_t)(byte >> 4) ^ ((uint16_t)byte << 3));
#endif
}

uint16_t bridge_crc(const uint8_t *p, uint16_t n, uint16_t crc) {
  while (n--) crc = bridge_crc_update(crc, *p++);
  return crc;
}

void bridge_init(void) {
  hal_uart_begin(BRIDGE_BAUD);
  HAL_ZERO_AGAIN(up = false; index_ = 0; started_once = false; stats = BridgeStats();)
}

void bridge_set_idle(void (*fn)(void)) { idle_fn = fn; }
bool bridge_up(void) { return up; }
void bridge_down(void) { up = false; }
const BridgeStats *bridge_stats(void) { return &stats; }
uint8_t bridge_index(void) { return index_; }

static void idle(void) {
  hal_wdt_pet();
  if (idle_fn) idle_fn();
}

// NOTE: 16-bit spans (every wait here is below 65 s): 32-bit time arithmetic costs flash at each use.
static void wait_ms(uint16_t ms) {
  uint16_t start = (uint16_t)hal_millis();
  while ((uint16_t)((uint16_t)hal_millis() - start) < ms) idle();
}

// One byte within timeout_ms, or -1. Only the long wait for a reply's start runs the idle hook.
static int16_t recv(uint16_t timeout_ms) {
  uint16_t start = (uint16_t)hal_millis();
  for (;;) {
    int16_t c = hal_uart_read();
    if (c >= 0) return c;
    if ((uint16_t)((uint16_t)hal_millis() - start) >= timeout_ms) return -1;
    if (timeout_ms > BRIDGE_BYTE_TIMEOUT_MS) idle();
  }
}

// The running CRC of the packet being sent, then of the reply being read (never both at once).
static uint16_t crc_;

// NOTE: out of line: the load and store of crc_ once, not in put and get each.
static __attribute__((noinline)) void crc_add(uint8_t b) { crc_ = bridge_crc_update(crc_, b); }

// NOTE: the idle hook before each byte: a packet of a few hundred bytes (a REST reply) takes ~10 ms at 250 kbaud, a
// whole period of the yaw sum's sampler, which the hook runs (exec_poll; the sum holds its last rate while unsampled).
static void put(uint8_t b) {
  crc_add(b);
  idle();
  hal_uart_put(b);
}

// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
static __attribute__((noinline)) void send(uint8_t idx, const uint8_t *a, uint16_t na, const uint8_t *b, uint16_t nb) {
  uint16_t n = (uint16_t)(na + nb);
  crc_ = 0xFFFF;
  put(0xFF);
  put(idx);
  put((uint8_t)(n >> 8));
  put((uint8_t)n);
  while (na--) put(*a++);
  while (nb--) put(*b++);
  uint16_t crc = crc_;
  put((uint8_t)(crc >> 8));
  put((uint8_t)crc);
  bump(&stats.tx);
}

// One reply byte, added to the running CRC.
static int16_t get(uint16_t timeout_ms) {
  int16_t c = recv(timeout_ms);
  if (c >= 0) crc_add((uint8_t)c);
  return c;
}

// Reads one reply for idx; returns its length (payload beyond rxmax is read and dropped) or -1.
static int16_t receive(uint8_t idx, uint8_t *rx, uint8_t rxmax) {
  crc_ = 0xFFFF;
  if (get(BRIDGE_REPLY_TIMEOUT_MS) != 0xFF) return -1;
  // NOTE: a stale reply of an earlier index is a failure, as in the stock code.
  if (get(BRIDGE_BYTE_TIMEOUT_MS) != idx) return -1;
  int16_t hi = get(BRIDGE_BYTE_TIMEOUT_MS);
  int16_t lo = get(BRIDGE_BYTE_TIMEOUT_MS);
  if (hi < 0 || lo < 0) return -1;
  uint16_t len = (uint16_t)(hi << 8 | lo);
  for (uint16_t i = 0; i < len; i++) {
    int16_t c = get(BRIDGE_BYTE_TIMEOUT_MS);
    if (c < 0) return -1;
    if (i < rxmax) rx[i] = (uint8_t)c;
  }
  uint16_t crc = crc_;
  hi = recv(BRIDGE_BYTE_TIMEOUT_MS);
  lo = recv(BRIDGE_BYTE_TIMEOUT_MS);
  if (hi < 0 || lo < 0) return -1;
  if ((uint16_t)(hi << 8 | lo) != crc) {
    bump(&stats.crc);
    return -1;
  }
  return (int16_t)(len < rxmax ? len : rxmax);
}

int16_t bridge_transfer(const uint8_t *a, uint16_t na, const uint8_t *b, uint16_t nb, uint8_t *rx,
                      uint8_t rxmax, uint8_t attempts) {
  for (uint8_t attempt = 0; attempt < attempts; attempt++) {
    if (attempt) bump(&stats.retry);
    send(index_, a, na, b, nb);
    int16_t n = receive(index_, rx, rxmax);
    if (n >= 0) {
      index_++;  // only a valid reply moves the index on
      bump(&stats.rx);
      return n;
    }
    wait_ms(BRIDGE_RETRY_DELAY_MS);
    hal_uart_flush_rx();
  }
  return BRIDGE_FAIL;
}

// What Bridge.begin() types into the Linux shell after the quit packet: bytes to send, and waits
// (a byte with the high bit set: that many 10 ms).
#define WAIT(ms) (uint8_t)(0x80 | (ms) / 10)
static const uint8_t shell_script[] PROGMEM = {
    0x03, WAIT(BRIDGE_SHELL_WAIT_MS), '\n', WAIT(BRIDGE_SHELL_WAIT_MS), '\n', WAIT(BRIDGE_RUN_WAIT_MS),
    'r', 'u', 'n', '-', 'b', 'r', 'i', 'd', 'g', 'e', '\n', WAIT(BRIDGE_RUN_WAIT_MS)};

bool bridge_start(void) {
  up = false;
  if (started_once) bump(&stats.restart);
  started_once = true;
  // 1. Silence: boot chatter from U-Boot and the kernel must be over (bounded rounds).
  for (uint8_t round = 1;; round++) {
    hal_uart_flush_rx();
    wait_ms(BRIDGE_SILENCE_MS);
    if (hal_uart_read() < 0) break;
    if (round >= BRIDGE_SILENCE_ROUNDS) return false;
  }
  uint8_t rx[4];
  // 2. Ask a running bridge.py to quit (one attempt), then start a fresh one from the shell.
  static const uint8_t quit[5] = {'X', 'X', 'X', 'X', 'X'};
  bridge_transfer(quit, 5, 0, 0, rx, sizeof rx, 1);
  for (uint8_t i = 0; i < sizeof shell_script; i++) {
    uint8_t b = pgm_read_byte(&shell_script[i]);
    if (b & 0x80) wait_ms((uint16_t)((b & 0x7F) * 10));
    else hal_uart_put(b);
  }
  hal_uart_flush_rx();
  // 3. Reset/version: [0, '1', '6', '1'] from bridge.py; byte 0 not 0 is a refusal.
  static const uint8_t reset[5] = {'X', 'X', '1', '0', '0'};
  int16_t n = bridge_transfer(reset, 5, 0, 0, rx, sizeof rx, BRIDGE_BEGIN_RETRIES);
  if (n < 1 || rx[0] != 0) return false;
  up = true;
  return true;
}

// A transfer whose failure takes the link down.
static int16_t call(const uint8_t *a, uint16_t na, const uint8_t *b, uint16_t nb, uint8_t *rx, uint8_t rxmax) {
  if (!up) return BRIDGE_FAIL;
  int16_t n = bridge_transfer(a, na, b, nb, rx, rxmax, BRIDGE_MAX_RETRIES);
  if (n < 0) up = false;
  return n;
}

// The header of a socket command: letter, id, then an optional byte. NOTE: static, so its callers need no
// stack frame (as reply1 below).
static uint8_t cmd[3];
// NOTE: the one-byte replies of the socket commands land here, not in a buffer on each caller's stack (every
// stack frame costs its function about 40 B of flash).
static uint8_t reply1;

// A socket command without its optional byte, then data; its one-byte reply in reply1. Returns the reply
// length or BRIDGE_FAIL. NOTE: out of line, with four arguments (its three callers load no more): -72 B.
static __attribute__((noinline)) int16_t sock(uint8_t letter, uint8_t id, const char *data, uint16_t n) {
  cmd[0] = letter;
  cmd[1] = id;
  return call(cmd, 2, (const uint8_t *)data, n, &reply1, 1);
}

bool bridge_listen(uint16_t port) {
  cmd[0] = 'N';
  cmd[1] = (uint8_t)(port >> 8);
  cmd[2] = (uint8_t)port;
  int16_t n = call(cmd, 3, (const uint8_t *)"127.0.0.1", 9, &reply1, 1);
  return n == 1 && reply1 == 1;
}

int16_t bridge_accept(void) {
  int16_t n = call((const uint8_t *)"k", 1, 0, 0, &reply1, 1);
  if (n < 0) return -2;
  return n == 0 ? -1 : reply1;
}

int16_t bridge_read(uint8_t id, uint8_t *buf, uint8_t max) {
  cmd[0] = 'K';
  cmd[1] = id;
  cmd[2] = max;
  return call(cmd, 3, 0, 0, buf, max);
}

bool bridge_write(uint8_t id, const char *data, uint16_t n) { return sock('l', id, data, n) >= 0; }

int8_t bridge_connected(uint8_t id) {
  int16_t n = sock('L', id, 0, 0);
  if (n < 0) return BRIDGE_FAIL;
  return (int8_t)(n == 1 && reply1 == 1);
}

bool bridge_close(uint8_t id) { return sock('j', id, 0, 0) >= 0; }
