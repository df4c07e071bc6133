// main: wires the modules together. start() brings up the hardware and the Serial1 role kept in
// EEPROM (Bridge REST server, or a line console); the loop runs the background and that role.
// Nothing of the Arduino core is linked: the USB console is our own CDC device (usb_cdc).
#include <avr/interrupt.h>
#include "background.h"
#include "config.h"
#include "console.h"
#include "exec.h"
#include "hal.h"
#include "imu.h"
#include "bridge.h"
#include "rest_server.h"
#include "servo.h"
#include "sonar.h"
#include "usb_cdc.h"

static bool serial1_console;

// NOTE: CDC drops the bytes at once when no host has opened the port; a host that opened it and does
// not read costs one USB_TX_TIMEOUT_MS, so the watchdog is petted per chunk.
static_assert(CONSOLE_CHUNK < 64, "usb_cdc_write sends one packet of at most 63 bytes (usb_cdc.h)");
static void usb_write(const uint8_t *b, uint16_t n) {  // n <= CONSOLE_CHUNK: the console's chunks
  hal_wdt_pet();
  usb_cdc_write(b, (uint8_t)n);
}

// What the REST server runs (rest_server.h): the executor, and the reply of a MOVE it started once that has ended.
uint16_t rest_exec(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r) {
  return exec_line(origin, line, state, r);
}

bool rest_deferred(Reply *r) {
  if (exec_move_waiting() != ORIGIN_REST) return false;
  exec_move_reply(r);
  return true;
}

// NOTE: every *_init runs once, here, on the state the C runtime cleared: they set only what does not start at zero
// (hal.h, HAL_ZERO_AGAIN).
static void start(void) {
  servo_init();
  imu_init();
  sonar_reset();
  serial1_console = exec_stored_console() == 1;
  exec_init(serial1_console);
  background_init(usb_cdc_read, usb_write);
  if (serial1_console) {
    hal_uart_begin(BRIDGE_BAUD);
  } else {
    bridge_init();
    bridge_set_idle(background_poll);
    rest_init();
  }
}

int main(void) {
  hal_init();  // NOTE: first: the USB start waits on Timer1
  sei();
  usb_cdc_init();
  start();
  for (;;) {
    background_poll();
    if (serial1_console) background_poll_serial1();
    else rest_poll();
  }
}
