// bridge_shim: the native tests' fake Linux side of the Bridge (tests/firmware/test_bridge/fake_bridge.cpp) as a
// shared object, so that tests/fuzz/test_bridges_agree.py can hold it against twin/bridge.py, the one Linux side.
//
//   void fb_reset(void)                                       a fresh fake, bridge.py already running
//   int  fb_feed(const uint8_t *b, size_t n, uint8_t *out, size_t cap)
//        feeds the bytes (packets from the sketch) and copies what the fake sent back to out; returns its
//        length, or -1 when out is too small
//   int  fb_running(void)                                     0 once a quit packet ended it
#include <stddef.h>
#include <string.h>
#include "fake_bridge.h"
#include "hal_host.h"

static FakeBridge *fake;

extern "C" void fb_reset(void) {
  hal_host_reset();
  delete fake;
  fake = new FakeBridge();
  fake->running = true;
}

extern "C" int fb_feed(const uint8_t *b, size_t n, uint8_t *out, size_t cap) {
  hal_host.uart_rx.clear();
  fake->on_bytes(b, (uint16_t)n);
  size_t m = hal_host.uart_rx.size();
  if (m > cap) return -1;
  for (size_t i = 0; i < m; i++) out[i] = hal_host.uart_rx[i];
  return (int)m;
}

extern "C" int fb_running(void) { return fake->running; }
