// Coverage-guided fuzz target (libFuzzer) for the Bridge packet decoder (firmware/lib/bridge/bridge.cpp) on the host
// HAL (firmware/lib/hal/hal_host.cpp, its simulated clock and Serial1). Built with ASan and UBSan
// (tests/fuzz/Makefile), so an out-of-bounds access, undefined behaviour or a hang fails the run.
//
// The input scripts the Linux side: it is cut into chunks, and each time the ATmega finishes sending a packet,
// the next chunk is what arrives on Serial1 in answer. A chunk is
//     len:u8 flags:u8 bytes[len]
// flags bit 0 set: the bytes are a payload that the script wraps in a well-formed reply frame (0xFF, the
// packet's own index, length, CRC), so the fuzzer gets past the CRC and into what the replies mean; bit 1 then
// spoils the CRC, bit 2 the index. Bit 0 clear: the bytes go out raw, whatever they are.
// One run: bridge_transfer() with rxmax and attempts from the first two input bytes, then the whole start-up
// (bridge_start) and, if the link came up, every socket command a REST server uses; then the REST server itself
// (firmware/lib/rest/rest_server.cpp) for a number of polls, whatever the link brings: start-ups, clients,
// request lines, deferred replies with keep-alives, an executor that parses each line as the firmware's does.
//
// Checked beyond "no crash": a transfer returns BRIDGE_FAIL or 0..rxmax and never writes past rxmax; the index
// moves on by exactly the good replies; no command takes longer than its retries allow (simulated time); the
// server hands the executor only finished lines within LINE_MAX, and never sends a packet longer than a reply.
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <vector>
#include "config.h"
#include "hal_host.h"
#include "bridge.h"
#include "rest_server.h"

static const uint8_t *script;
static size_t script_left;

// The packet the ATmega is sending, byte by byte: its index and length, to know when it is complete.
static std::vector<uint8_t> sending;

static void answer(uint8_t index) {
  if (script_left < 2) return;  // the script is over: the Linux side stays silent
  size_t len = script[0];
  uint8_t flags = script[1];
  script += 2;
  script_left -= 2;
  if (len > script_left) len = script_left;
  if (flags & 1) {
    std::vector<uint8_t> f = {0xFF, (uint8_t)(index + ((flags & 4) ? 1 : 0)), (uint8_t)(len >> 8), (uint8_t)len};
    f.insert(f.end(), script, script + len);
    uint16_t crc = bridge_crc(f.data(), (uint16_t)f.size(), 0xFFFF) ^ ((flags & 2) ? 0x0100 : 0);
    f.push_back((uint8_t)(crc >> 8));
    f.push_back((uint8_t)crc);
    hal_host.uart_rx.insert(hal_host.uart_rx.end(), f.begin(), f.end());
  } else {
    hal_host.uart_rx.insert(hal_host.uart_rx.end(), script, script + len);
  }
  script += len;
  script_left -= len;
}

static void fail(const char *what);

static void on_tx(const uint8_t *buf, uint16_t n) {
  for (uint16_t i = 0; i < n; i++) {
    if (sending.empty() && buf[i] != 0xFF) continue;  // shell text of the start-up, not a packet
    sending.push_back(buf[i]);
    if (sending.size() >= 4 && sending.size() == 4u + (size_t)(sending[2] << 8 | sending[3]) + 2u) {
      uint8_t index = sending[1];
      // 'l' id data: a write to a REST client carries at most one whole reply (header block + JSON)
      if (sending.size() > 6 && sending[4] == 'l' && sending.size() - 8 > REST_REPLY_MAX) fail("write too long");
      sending.clear();
      answer(index);
    }
  }
}

// The executor the server calls: checks what it is handed, parses the line like the firmware's executor, and
// defers a MOVE (its reply comes from rest_deferred() a few polls later) to reach the keep-alive path.
static int deferred_polls;
static const bool trace = getenv("FUZZ_TRACE") != nullptr;  // FUZZ_TRACE=1 build/fuzz/fuzz_bridge FILE: what runs

uint16_t rest_exec(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r) {  // rest_server.h
  if (origin != ORIGIN_REST) fail("exec: origin is not REST");
  if (line->len > LINE_MAX) fail("exec: line longer than LINE_MAX");
  if (state != LINE_READY && state != LINE_ERROR) fail("exec: line not finished");
  Command cmd;
  uint8_t err = state == LINE_ERROR ? line->error : proto_parse(line->buf, &cmd);
  if (trace) fprintf(stderr, "fuzz_bridge: exec [%.*s] -> error %u\n", (int)line->len, line->buf, err);
  if (!err && cmd.id == CMD_MOVE && deferred_polls < 0) {
    deferred_polls = 1 + cmd.arg[5];
    return EXEC_DEFERRED;
  }
  if (err) {
    reply_error(r, err);
    return error_http(err);
  }
  reply_stop(r, false);
  return 200;
}

bool rest_deferred(Reply *r) {  // rest_server.h
  if (deferred_polls < 0 || --deferred_polls > 0) return false;
  deferred_polls = -1;
  if (trace) fprintf(stderr, "fuzz_bridge: deferred reply done\n");
  const GaitResult g = {1, 1, 1234, false};
  reply_move(r, &g);
  return true;
}

static void fail(const char *what) {
  fprintf(stderr, "fuzz_bridge: %s\n", what);
  abort();
}

// The longest one socket command may take: every retry waiting for a reply's start and its bytes.
static const uint64_t CALL_MAX_US =
    (uint64_t)BRIDGE_MAX_RETRIES * (BRIDGE_REPLY_TIMEOUT_MS + BRIDGE_RETRY_DELAY_MS + 300u * BRIDGE_BYTE_TIMEOUT_MS) *
    1000u * 2u;

static void bounded(uint64_t since_us, const char *what) {
  if (hal_host.now_us - since_us > CALL_MAX_US) fail(what);
}

// Every socket command the REST server uses, once, on a link that is up.
static void sockets(void) {
  uint64_t t = hal_host.now_us;
  bridge_listen(BRIDGE_PORT);
  bounded(t, "listen did not end in time");
  t = hal_host.now_us;
  int16_t id = bridge_accept();
  bounded(t, "accept did not end in time");
  if (id < -2 || id > 255) fail("accept returned no id, -1 or -2");
  uint8_t buf[BRIDGE_RX_MAX + 16];
  memset(buf, 0xA5, sizeof buf);
  t = hal_host.now_us;
  int16_t got = bridge_read(id >= 0 ? (uint8_t)id : 0, buf, BRIDGE_RX_MAX);
  bounded(t, "read did not end in time");
  if (!(got == BRIDGE_FAIL || (got >= 0 && got <= BRIDGE_RX_MAX))) fail("read length outside 0..max");
  for (size_t b = BRIDGE_RX_MAX; b < sizeof buf; b++)
    if (buf[b] != 0xA5) fail("read wrote past max");
  t = hal_host.now_us;
  int8_t c = bridge_connected(0);
  bounded(t, "connected did not end in time");
  if (c != BRIDGE_FAIL && c != 0 && c != 1) fail("connected returned no 1, 0 or -1");
  bridge_write(0, "{\"stop\":true}", 13);
  bridge_close(0);
  bounded(t, "write/close did not end in time");
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 2) return 0;
  hal_host_reset();
  hal_host.poll_step_us = 20000;  // each timeout passes within a few polls
  hal_host.on_uart_tx = on_tx;
  sending.clear();
  bridge_init();
  uint8_t rxmax = (uint8_t)(1 + data[0] % BRIDGE_RX_MAX);
  uint8_t attempts = (uint8_t)(1 + data[1] % 3);
  script = data + 2;
  script_left = size - 2;

  // 1. One raw transfer into a buffer with a guard zone behind rxmax.
  uint8_t rx[BRIDGE_RX_MAX + 16];
  memset(rx, 0xA5, sizeof rx);
  const BridgeStats before = *bridge_stats();
  uint8_t index = bridge_index();
  const uint8_t k[1] = {'k'};
  int16_t n = bridge_transfer(k, 1, nullptr, 0, rx, rxmax, attempts);
  if (!(n == BRIDGE_FAIL || (n >= 0 && n <= rxmax))) fail("transfer length outside 0..rxmax");
  for (size_t b = rxmax; b < sizeof rx; b++)
    if (rx[b] != 0xA5) fail("transfer wrote past rxmax");
  if (bridge_index() != (uint8_t)(index + (n >= 0 ? 1 : 0))) fail("index did not follow the good replies");
  if (bridge_stats()->rx - before.rx != (n >= 0 ? 1u : 0u)) fail("rx count does not match");
  if (bridge_stats()->tx - before.tx > attempts) fail("more packets than attempts");

  // 2. The start-up, then what the REST server does with a link that is up.
  uint64_t t = hal_host.now_us;
  bool started = bridge_start();
  bounded(t, "bridge_start did not end in time");
  if (started != bridge_up()) fail("bridge_start's result differs from bridge_up()");
  if (trace) fprintf(stderr, "fuzz_bridge: transfer %d, link %s\n", n, started ? "up" : "down");
  if (started) sockets();

  // 3. The REST server on whatever the rest of the script brings.
  rest_init();
  deferred_polls = -1;
  for (int poll = 0; poll < 40 && script_left >= 2; poll++) {
    t = hal_host.now_us;
    rest_poll();
    bounded(t, "rest_poll did not end in time");
  }
  return 0;
}
