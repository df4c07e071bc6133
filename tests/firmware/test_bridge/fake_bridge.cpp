// fake_bridge: see fake_bridge.h.
#include "fake_bridge.h"
#include "bridge.h"
#include "hal_host.h"

// NOTE: the firmware's CRC (bridge_crc), not a second one: test_bridge checks it against the CRC's definition
// and the fact sheet's packets, byte for byte.
std::vector<uint8_t> frame(uint8_t index, const std::vector<uint8_t> &payload) {
  std::vector<uint8_t> f = {0xFF, index, (uint8_t)(payload.size() >> 8), (uint8_t)payload.size()};
  f.insert(f.end(), payload.begin(), payload.end());
  uint16_t crc = bridge_crc(f.data(), (uint16_t)f.size(), 0xFFFF);
  f.push_back((uint8_t)(crc >> 8));
  f.push_back((uint8_t)crc);
  return f;
}

void FakeBridge::attach() {
  hal_host.on_uart_tx = [this](const uint8_t *p, uint16_t n) { on_bytes(p, n); };
}

int FakeBridge::connect(const std::string &request) {
  int id = next_id++;
  clients[id].to_sketch = request;
  pending.push_back(id);
  return id;
}

void FakeBridge::on_bytes(const uint8_t *p, uint16_t n) {
  for (uint16_t i = 0; i < n; i++) {
    uint8_t b = p[i];
    if (!running) {  // the login shell
      shell += (char)b;
      if (answer_shell && shell.size() >= 11 && shell.compare(shell.size() - 11, 11, "run-bridge\n") == 0) {
        running = true;
        expected = 999;
        have_cache = false;
        rx_.clear();
      }
      continue;
    }
    // packet.py hunts for 0xFF, then reads index, length, payload, CRC.
    if (rx_.empty() && b != 0xFF) continue;
    rx_.push_back(b);
    if (rx_.size() < 4) continue;
    size_t len = (size_t)rx_[2] << 8 | rx_[3];
    if (rx_.size() < 4 + len + 2) continue;
    uint16_t crc = bridge_crc(rx_.data(), (uint16_t)(4 + len), 0xFFFF);
    uint16_t got = (uint16_t)(rx_[4 + len] << 8 | rx_[5 + len]);
    std::vector<uint8_t> payload(rx_.begin() + 4, rx_.begin() + 4 + (long)len);
    uint8_t index = rx_[1];
    rx_.clear();
    if (crc != got) continue;  // dropped silently
    packet(index, payload);
  }
}

void FakeBridge::packet(uint8_t index, const std::vector<uint8_t> &payload) {
  requests.push_back(payload);
  indexes.push_back(index);
  if (payload.size() == 5 && payload[0] == 'X' && payload[1] == 'X') expected = index;  // resync
  if (index != expected) {
    if (have_cache) reply(index, cache);  // a retransmit: the cached reply, nothing executed
    return;
  }
  if (payload == std::vector<uint8_t>{'X', 'X', 'X', 'X', 'X'}) {  // quit: bridge.py says goodbye, replies, ends
    static const char goodbye[] = "Goodbye...\n";
    executed.push_back("X");
    hal_host.uart_rx.insert(hal_host.uart_rx.end(), goodbye, goodbye + sizeof goodbye - 1);
    reply(index, {});
    running = false;
    return;
  }
  std::vector<uint8_t> r = execute(payload);
  executed.push_back(payload.empty() ? std::string() : std::string(1, (char)payload[0]));
  expected = (index + 1) & 0xFF;
  cache = r;
  have_cache = true;
  reply(index, r);
}

// NOTE: answers as twin/bridge.py does for every command the firmware sends (tests/fuzz/test_bridges_agree.py
// checks it): an empty or malformed payload gets an empty reply.
std::vector<uint8_t> FakeBridge::execute(const std::vector<uint8_t> &p) {
  auto id_of = [&](size_t i) { return p.size() > i ? (int)p[i] : -1; };
  if (p.empty() || (p[0] != 'X' && p[0] != 'k' && p.size() < 2)) return {};
  switch (p[0]) {
    case 'X':
      if (p.size() < 2 || p[1] != 'X') return {1};
      if (refuse_reset || p.size() < 5 || p[2] != '1' || p[3] != '0' || p[4] != '0') return {2};
      return {0, '1', '6', '1'};
    case 'N':
      if (p.size() < 3) return {};
      listening_port = p[1] << 8 | p[2];
      return {1};
    case 'k': {
      if (pending.empty()) return {};
      int id = pending.front();
      pending.erase(pending.begin());
      return {(uint8_t)id};
    }
    case 'K': {
      auto it = clients.find(id_of(1));
      if (it == clients.end()) return {};
      size_t n = std::min<size_t>(p.size() > 2 ? p[2] : 64, it->second.to_sketch.size());
      std::vector<uint8_t> out(it->second.to_sketch.begin(), it->second.to_sketch.begin() + (long)n);
      it->second.to_sketch.erase(0, n);
      return out;
    }
    case 'l': {
      auto it = clients.find(id_of(1));
      if (it != clients.end()) it->second.from_sketch.append(p.begin() + 2, p.end());
      return {};
    }
    case 'L': {
      auto it = clients.find(id_of(1));
      return {(uint8_t)(it != clients.end() && it->second.open && !it->second.peer_gone)};
    }
    case 'j': {
      auto it = clients.find(id_of(1));
      if (it != clients.end()) it->second.open = false;
      return {};
    }
    default:
      return {};
  }
}

void FakeBridge::reply(uint8_t index, const std::vector<uint8_t> &payload) {
  if (drop_replies > 0) {
    drop_replies--;
    return;
  }
  std::vector<uint8_t> f = frame(index, payload);
  if (corrupt_replies > 0) {
    corrupt_replies--;
    f.back() ^= 0x01;
  }
  int copies = 1;
  if (duplicate_replies > 0) {
    duplicate_replies--;
    copies = 2;
  }
  for (int c = 0; c < copies; c++) hal_host.uart_rx.insert(hal_host.uart_rx.end(), f.begin(), f.end());
}
