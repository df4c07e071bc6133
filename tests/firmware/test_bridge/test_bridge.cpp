// Bridge framing, start-up, retries and index handling, against fake_bridge (a bridge.py model).
#include <gtest/gtest.h>
#include <string>
#include "config.h"
#include "fake_bridge.h"
#include "hal_host.h"
#include "bridge.h"

using Bytes = std::vector<uint8_t>;

static Bytes hex(const char *s) {
  Bytes out;
  for (const char *p = s; *p;) {
    while (*p == ' ') p++;
    if (!*p) break;
    out.push_back((uint8_t)std::stoi(std::string(p, 2), nullptr, 16));
    p += 2;
  }
  return out;
}

class Link : public ::testing::Test {
 protected:
  FakeBridge bridge;
  void SetUp() override {
    hal_host_reset();
    hal_host.poll_step_us = 5;
    bridge.attach();
    bridge_init();
  }
  void start() {
    ASSERT_TRUE(bridge_start());
    hal_host.uart_tx.clear();
  }
};

// CRC-16/MCRF4XX by its definition (reflected polynomial 0x8408, initial 0xFFFF, no final XOR), bit by bit:
// the reference the firmware's byte-wise formula is checked against (the fake bridge uses the firmware's).
static uint16_t crc_mcrf4xx(const uint8_t *p, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; i++) {
    crc ^= p[i];
    for (int b = 0; b < 8; b++) crc = (crc & 1) ? (uint16_t)((crc >> 1) ^ 0x8408) : (uint16_t)(crc >> 1);
  }
  return crc;
}

TEST(Crc, CheckValueAndAvrFormula) {
  const uint8_t check[] = "123456789";
  EXPECT_EQ(bridge_crc(check, 9, 0xFFFF), 0x6F91);
  EXPECT_EQ(crc_mcrf4xx(check, 9), 0x6F91);
  uint32_t seed = 1;
  for (int n = 0; n < 2000; n++) {  // byte-wise (firmware) against bit-wise (reference)
    uint8_t buf[32];
    size_t len = (size_t)(n % 32);
    for (size_t i = 0; i < len; i++) buf[i] = (uint8_t)((seed = seed * 1103515245u + 12345u) >> 16);
    ASSERT_EQ(bridge_crc(buf, (uint16_t)len, 0xFFFF), crc_mcrf4xx(buf, len));
  }
}

TEST(Frame, WorkedPacketsOfTheFactSheet) {  // known answers (docs/bridge.md): the codec of both sides
  EXPECT_EQ(frame(0, {'X', 'X', 'X', 'X', 'X'}), hex("FF 00 00 05 58 58 58 58 58 7F F9"));
  EXPECT_EQ(frame(0, {'X', 'X', '1', '0', '0'}), hex("FF 00 00 05 58 58 31 30 30 A2 71"));
  EXPECT_EQ(frame(0, {0, '1', '6', '1'}), hex("FF 00 00 04 00 31 36 31 BD BF"));
  EXPECT_EQ(frame(1, {'k'}), hex("FF 01 00 01 6B 1D 64"));
  EXPECT_EQ(frame(1, {}), hex("FF 01 00 00 9C 2F"));
}

TEST_F(Link, StartUpSequenceByteForByte) {
  hal_host.uart_rx.assign({'U', '-', 'B', 'o', 'o', 't'});  // boot chatter: waited out
  ASSERT_TRUE(bridge_start());
  const Bytes &tx = hal_host.uart_tx;
  Bytes quit = hex("FF 00 00 05 58 58 58 58 58 7F F9");
  Bytes shell = {0x03, '\n', '\n', 'r', 'u', 'n', '-', 'b', 'r', 'i', 'd', 'g', 'e', '\n'};
  Bytes reset = hex("FF 00 00 05 58 58 31 30 30 A2 71");
  Bytes expect = quit;
  expect.insert(expect.end(), shell.begin(), shell.end());
  expect.insert(expect.end(), reset.begin(), reset.end());
  EXPECT_EQ(tx, expect);
  EXPECT_TRUE(bridge.running);
  EXPECT_EQ(bridge_index(), 1);  // the quit went unanswered (shell); the reset's reply moved it on
  EXPECT_TRUE(bridge_up());
  // The first accept after start-up is the fact sheet's packet with index 1, and the empty reply
  // of index 1 means "no client".
  hal_host.uart_tx.clear();
  EXPECT_EQ(bridge_accept(), -1);
  EXPECT_EQ(hal_host.uart_tx, hex("FF 01 00 01 6B 1D 64"));
}

TEST_F(Link, StartUpWaitsForSilenceAndTimesItself) {
  uint64_t t0 = hal_host.now_us;
  start();
  uint64_t took_ms = (hal_host.now_us - t0) / 1000;
  // silence 1 s, quit reply wait 0.2 s + 0.1 s, shell 1.5 s
  EXPECT_GE(took_ms, 2700u);
  EXPECT_LE(took_ms, 3200u);
}

TEST_F(Link, StartUpQuitsARunningBridge) {
  bridge.running = true;  // an old bridge.py from before the reset
  start();
  ASSERT_GE(bridge.executed.size(), 2u);
  EXPECT_EQ(bridge.executed[0], "X");  // the quit
  EXPECT_EQ(bridge.requests[0], Bytes({'X', 'X', 'X', 'X', 'X'}));
  EXPECT_TRUE(bridge.running);  // restarted from the shell
  EXPECT_EQ(bridge.shell.substr(bridge.shell.size() - 11), "run-bridge\n");
}

TEST_F(Link, StartUpGivesUpWithinBoundsWithoutLinux) {
  bridge.answer_shell = false;
  uint64_t t0 = hal_host.now_us;
  EXPECT_FALSE(bridge_start());
  EXPECT_FALSE(bridge_up());
  uint64_t took_ms = (hal_host.now_us - t0) / 1000;
  EXPECT_LE(took_ms, 3000u + BRIDGE_BEGIN_RETRIES * (BRIDGE_REPLY_TIMEOUT_MS + BRIDGE_RETRY_DELAY_MS + 20u));
}

TEST_F(Link, StartUpGivesUpOnEndlessChatter) {
  hal_host.on_advance = [] {
    if (hal_host.now_us % 100000 < 50) hal_host.uart_rx.push_back('.');  // a byte every 100 ms
  };
  EXPECT_FALSE(bridge_start());
  EXPECT_TRUE(bridge.shell.empty());  // nothing typed into a console that is still talking
}

TEST_F(Link, RefusedResetLeavesTheLinkDown) {
  bridge.refuse_reset = true;
  EXPECT_FALSE(bridge_start());
  EXPECT_FALSE(bridge_up());
}

TEST_F(Link, LostReplyIsRetriedWithTheSameIndex) {
  start();
  uint8_t idx = bridge_index();
  bridge.drop_replies = 2;
  EXPECT_EQ(bridge_accept(), -1);
  ASSERT_EQ(bridge.indexes.size() >= 3, true);
  size_t n = bridge.indexes.size();
  EXPECT_EQ(bridge.indexes[n - 1], idx);
  EXPECT_EQ(bridge.indexes[n - 2], idx);
  EXPECT_EQ(bridge.indexes[n - 3], idx);
  EXPECT_EQ(bridge_index(), (uint8_t)(idx + 1));
  EXPECT_EQ(bridge_stats()->retry, 2u);
  // executed once, answered from the cache twice
  EXPECT_EQ(std::count(bridge.executed.begin(), bridge.executed.end(), "k"), 1);
}

TEST_F(Link, CorruptedReplyIsCountedAndRetried) {
  start();
  bridge.corrupt_replies = 1;
  bridge.connect("status\r\n");
  EXPECT_EQ(bridge_accept(), 0);
  EXPECT_EQ(bridge_stats()->crc, 1u);
  EXPECT_EQ(bridge_stats()->retry, 1u);
  EXPECT_EQ(std::count(bridge.executed.begin(), bridge.executed.end(), "k"), 1);  // not accepted twice
}

TEST_F(Link, DuplicateReplyDoesNotConfuseTheNextTransfer) {
  start();
  int id = bridge.connect("us/0/1\r\n");
  bridge.duplicate_replies = 1;
  EXPECT_EQ(bridge_accept(), id);
  uint8_t buf[64];
  int16_t n = bridge_read((uint8_t)id, buf, sizeof buf);  // the stale copy arrives first
  ASSERT_EQ(n, 8);
  EXPECT_EQ(std::string((char *)buf, 8), "us/0/1\r\n");
  EXPECT_EQ(std::count(bridge.executed.begin(), bridge.executed.end(), "K"), 1);
  EXPECT_TRUE(bridge_up());
}

TEST_F(Link, IndexWrapsAfter255) {
  start();
  for (int i = 0; i < 300; i++) ASSERT_EQ(bridge_accept(), -1) << i;
  EXPECT_EQ(bridge_index(), (uint8_t)(1 + 300));
  EXPECT_EQ(bridge_stats()->retry, 0u);
}

TEST_F(Link, DeadBridgeTakesTheLinkDownWithinBounds) {
  start();
  bridge.running = false;  // bridge.py died; the shell swallows everything
  uint64_t t0 = hal_host.now_us;
  EXPECT_EQ(bridge_accept(), -2);
  EXPECT_FALSE(bridge_up());
  uint64_t took_ms = (hal_host.now_us - t0) / 1000;
  EXPECT_LE(took_ms, (uint64_t)BRIDGE_MAX_RETRIES * (BRIDGE_REPLY_TIMEOUT_MS + BRIDGE_RETRY_DELAY_MS + 10));
  EXPECT_EQ(bridge_stats()->retry, (uint32_t)BRIDGE_MAX_RETRIES - 1);
  EXPECT_EQ(bridge_accept(), -2);  // no transfer while down
}

TEST_F(Link, RestartedBridgeIsResyncedByTheNextStart) {
  start();
  EXPECT_EQ(bridge_accept(), -1);
  bridge.expected = 999;  // bridge.py restarted behind the sketch: every call times out
  bridge.have_cache = false;
  EXPECT_EQ(bridge_accept(), -2);
  ASSERT_TRUE(bridge_start());
  EXPECT_EQ(bridge_stats()->restart, 1u);  // one start after the first
  EXPECT_EQ(bridge_accept(), -1);
}

TEST_F(Link, OversizedReplyIsCutNotOverrun) {
  start();
  int id = bridge.connect(std::string(40, 'a'));
  ASSERT_EQ(bridge_accept(), id);
  uint8_t buf[8 + 4];
  memset(buf, 0xEE, sizeof buf);
  // K asks for 8 bytes; the model honours maxlen, so ask the raw transfer for fewer than it sends.
  uint8_t cmd[3] = {'K', (uint8_t)id, 20};
  int16_t n = bridge_transfer(cmd, 3, nullptr, 0, buf, 8, 1);
  EXPECT_EQ(n, 8);
  for (int i = 8; i < 12; i++) EXPECT_EQ(buf[i], 0xEE);
}

TEST_F(Link, SocketCommandsOnTheWire) {
  start();
  ASSERT_TRUE(bridge_listen(BRIDGE_PORT));
  EXPECT_EQ(bridge.listening_port, 5555);
  EXPECT_EQ(bridge.requests.back(), Bytes({'N', 0x15, 0xB3, '1', '2', '7', '.', '0', '.', '0', '.', '1'}));
  int id = bridge.connect("x\r\n");
  ASSERT_EQ(bridge_accept(), id);
  EXPECT_EQ(bridge_connected((uint8_t)id), 1);
  ASSERT_TRUE(bridge_write((uint8_t)id, "hello", 5));
  EXPECT_EQ(bridge.requests.back(), Bytes({'l', (uint8_t)id, 'h', 'e', 'l', 'l', 'o'}));
  ASSERT_TRUE(bridge_close((uint8_t)id));
  EXPECT_EQ(bridge.requests.back(), Bytes({'j', (uint8_t)id}));
  EXPECT_EQ(bridge_connected((uint8_t)id), 0);
  EXPECT_EQ(bridge.clients[id].from_sketch, "hello");
}

static int idle_calls;
static void count_idle(void) { idle_calls++; }

TEST_F(Link, SendingAPacketRunsTheIdleHookPerByte) {
  // a long packet (a REST reply: ~250 B, 10 ms at 250 kbaud) must not keep the background (the yaw sum's sampler,
  // the gait) from running: the idle hook runs before every byte sent, not only while a reply is awaited
  start();
  ASSERT_TRUE(bridge_listen(BRIDGE_PORT));
  int id = bridge.connect("x\r\n");
  ASSERT_EQ(bridge_accept(), id);
  std::string body(200, 'a');
  idle_calls = 0;
  bridge_set_idle(count_idle);
  ASSERT_TRUE(bridge_write((uint8_t)id, body.c_str(), (uint16_t)body.size()));
  bridge_set_idle(nullptr);
  EXPECT_GE(idle_calls, 200 + 6);  // payload, header and CRC bytes of the packet
  EXPECT_EQ(bridge.clients[id].from_sketch, body);
}
