// fake_bridge: the test double of the Bridge's Linux side for the native tests, following bridge.py's packet.py
// (expected index 999 until an "XX" packet resyncs it, the cached reply re-sent for a repeated
// index, replies stamped with the request's index) and the socket commands of sockets.py.
// Before `run-bridge` is typed, bytes go to a shell. Faults can be injected per reply.
// NOTE: the one Linux side is host_sdk's twin/bridge.py: the twin and the HIL suite run the real ELF against it.
// This double exists for what that one cannot give: the firmware's modules on the host in simulated time, with
// replies dropped, corrupted, duplicated or refused on demand. It frames with the firmware's own codec
// (bridge_crc), so the packet format is written once on this side; what it models of packet.py and sockets.py is
// held against twin/bridge.py byte for byte by tests/fuzz/test_bridges_agree.py (through tests/fuzz/bridge_shim).
#pragma once
#include <stdint.h>
#include <map>
#include <string>
#include <vector>

std::vector<uint8_t> frame(uint8_t index, const std::vector<uint8_t> &payload);  // packet bytes

struct FakeClient {
  std::string to_sketch;    // what the HTTP side sent, not yet read by the sketch
  std::string from_sketch;  // what the sketch wrote with `l`
  bool open = true;         // closed by `j`
  bool peer_gone = false;   // the HTTP side hung up
};

struct FakeBridge {
  bool running = false;          // bridge.py started (by "run-bridge\n" from the shell)
  bool answer_shell = true;      // false: nothing on the Linux side starts a bridge
  std::string shell;             // bytes typed into the shell
  int expected = 999;
  bool have_cache = false;
  std::vector<uint8_t> cache;    // last reply payload
  std::vector<std::vector<uint8_t>> requests;  // payloads received with a good CRC
  std::vector<uint8_t> indexes;                // their indexes
  std::vector<std::string> executed;           // command letters executed (not duplicates)
  int drop_replies = 0;          // swallow this many replies
  int corrupt_replies = 0;       // flip a CRC bit in this many replies
  int duplicate_replies = 0;     // send this many replies twice
  bool refuse_reset = false;     // reply [2] to XX100
  int listening_port = -1;
  std::map<int, FakeClient> clients;
  std::vector<int> pending;      // accepted by the OS, not yet taken with `k`
  int next_id = 0;

  void attach();                 // hooks into hal_host's Serial1
  void on_bytes(const uint8_t *p, uint16_t n);
  int connect(const std::string &request);  // an HTTP client connects and sends its line
 private:
  std::vector<uint8_t> rx_;      // bytes of the packet being received
  void packet(uint8_t index, const std::vector<uint8_t> &payload);
  std::vector<uint8_t> execute(const std::vector<uint8_t> &payload);
  void reply(uint8_t index, const std::vector<uint8_t> &payload);
};
