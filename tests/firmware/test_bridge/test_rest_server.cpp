// The REST server over the fake bridge: one `l` packet per reply with its Status header block,
// then `j`; MOVE replies deferred with keep-alive spaces while other clients are served.
#include <gtest/gtest.h>
#include <string>
#include "config.h"
#include "fake_bridge.h"
#include "hal_host.h"
#include "bridge.h"
#include "rest_server.h"

static bool moving, move_finished;
static int executed;

// The test's executor and deferred reply, as the program that links the REST server defines them (rest_server.h).
uint16_t rest_exec(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r) {
  EXPECT_EQ(origin, ORIGIN_REST);
  executed++;
  Command cmd;
  uint8_t err = state == LINE_ERROR ? line->error : proto_parse(line->buf, &cmd);
  if (!err && moving && cmd.id == CMD_MOVE) err = ERR_BUSY;
  if (err) {
    reply_error(r, err);
    return error_http(err);
  }
  if (cmd.id == CMD_MOVE) {
    moving = true;
    return EXEC_DEFERRED;
  }
  if (cmd.id == CMD_STOP) {
    reply_stop(r, moving);
    if (moving) move_finished = true;
    moving = false;
    return 200;
  }
  reply_servo(r, 1, 1500);
  return 200;
}

bool rest_deferred(Reply *r) {
  if (!move_finished) return false;
  move_finished = false;
  const GaitResult g = {1, 0, 410, true};
  reply_move(r, &g);
  return true;
}

class Server : public ::testing::Test {
 protected:
  FakeBridge bridge;
  void SetUp() override {
    hal_host_reset();
    hal_host.poll_step_us = 5;
    bridge.attach();
    moving = move_finished = false;
    executed = 0;
    bridge_init();
    rest_init();
  }
  void run_ms(uint32_t ms) {
    uint64_t end = hal_host.now_us + (uint64_t)ms * 1000;
    while (hal_host.now_us < end) rest_poll();
  }
  size_t writes_to(int id) {
    size_t n = 0;
    for (auto &p : bridge.requests)
      if (p.size() >= 2 && p[0] == 'l' && p[1] == id) n++;
    return n;
  }
};

static const char *OK_HEAD = "Status: 200\r\nContent-Type: application/json\r\n\r\n";

TEST_F(Server, StartsTheLinkAndListensOn5555) {
  run_ms(4000);
  EXPECT_TRUE(rest_listening());
  EXPECT_EQ(bridge.listening_port, 5555);
}

TEST_F(Server, AnswersARequestInOnePacketThenCloses) {
  run_ms(4000);
  int id = bridge.connect("servo/1\r\n");
  run_ms(200);
  FakeClient &c = bridge.clients[id];
  EXPECT_EQ(c.from_sketch, std::string(OK_HEAD) + "{\"servo\":1,\"us\":1500}");
  EXPECT_FALSE(c.open);
  EXPECT_EQ(writes_to(id), 1u);
  EXPECT_EQ(executed, 1);
}

TEST_F(Server, ErrorsCarryTheirHttpStatus) {
  run_ms(4000);
  int a = bridge.connect("foo\r\n");
  run_ms(200);
  int b = bridge.connect(std::string(70, 'u') + "\r\n");
  run_ms(200);
  int c = bridge.connect("us/9\r\n");
  run_ms(200);
  EXPECT_EQ(bridge.clients[a].from_sketch,
            "Status: 404\r\nContent-Type: application/json\r\n\r\n{\"err\":1,\"name\":\"unknown_command\"}");
  EXPECT_EQ(bridge.clients[b].from_sketch,
            "Status: 413\r\nContent-Type: application/json\r\n\r\n{\"err\":5,\"name\":\"line_too_long\"}");
  EXPECT_EQ(bridge.clients[c].from_sketch,
            "Status: 400\r\nContent-Type: application/json\r\n\r\n{\"err\":4,\"name\":\"out_of_range\"}");
}

TEST_F(Server, LineSplitAcrossReadsIsJoined) {
  run_ms(4000);
  int id = bridge.connect("");
  run_ms(100);
  bridge.clients[id].to_sketch = "ser";
  run_ms(100);
  bridge.clients[id].to_sketch = "vo/1\r\n";
  run_ms(200);
  EXPECT_EQ(bridge.clients[id].from_sketch, std::string(OK_HEAD) + "{\"servo\":1,\"us\":1500}");
}

TEST_F(Server, MoveGetsHeaderKeepAlivesAndStopFromAnotherClient) {
  run_ms(4000);
  int mover = bridge.connect("move/-60/0/0/0/100/1\r\n");
  run_ms(100);
  EXPECT_EQ(bridge.clients[mover].from_sketch, OK_HEAD);  // header at once
  EXPECT_TRUE(bridge.clients[mover].open);
  run_ms(3050);
  EXPECT_EQ(bridge.clients[mover].from_sketch, std::string(OK_HEAD) + "   ");  // one space a second
  int busy = bridge.connect("move/0/0/0/0/100/1\r\n");
  run_ms(200);
  EXPECT_EQ(bridge.clients[busy].from_sketch,
            "Status: 409\r\nContent-Type: application/json\r\n\r\n{\"err\":8,\"name\":\"busy\"}");
  int stopper = bridge.connect("stop\r\n");
  run_ms(200);
  EXPECT_EQ(bridge.clients[stopper].from_sketch, std::string(OK_HEAD) + "{\"stop\":true,\"was\":\"moving\"}");
  EXPECT_EQ(bridge.clients[mover].from_sketch,
            std::string(OK_HEAD) + "   {\"move\":1,\"done\":0,\"ms\":410,\"stopped\":true}");
  EXPECT_FALSE(bridge.clients[mover].open);
}

TEST_F(Server, SilentClientIsClosedAfterItsTimeout) {
  run_ms(4000);
  int id = bridge.connect("");
  run_ms(BRIDGE_CLIENT_TIMEOUT_MS - 200);
  EXPECT_TRUE(bridge.clients[id].open);
  run_ms(400);
  EXPECT_FALSE(bridge.clients[id].open);
  EXPECT_EQ(executed, 0);
  int next = bridge.connect("servo/1\r\n");  // the server is free again
  run_ms(200);
  EXPECT_FALSE(bridge.clients[next].from_sketch.empty());
}

TEST_F(Server, VanishedClientIsClosed) {
  run_ms(4000);
  int id = bridge.connect("");
  bridge.clients[id].peer_gone = true;
  run_ms(200);
  EXPECT_FALSE(bridge.clients[id].open);
}

TEST_F(Server, DeadBridgeIsRestartedAndServesAgain) {
  run_ms(4000);
  bridge.running = false;  // bridge.py killed; the login shell is back
  bridge.shell.clear();
  run_ms(20000);
  EXPECT_TRUE(rest_listening());
  EXPECT_GE(bridge_stats()->restart, 1u);
  EXPECT_NE(bridge.shell.find("run-bridge\n"), std::string::npos);
  int id = bridge.connect("servo/1\r\n");
  run_ms(300);
  EXPECT_EQ(bridge.clients[id].from_sketch, std::string(OK_HEAD) + "{\"servo\":1,\"us\":1500}");
}
