// main: wires the modules to the Arduino core. start() brings up the hardware and the Serial1 role
// kept in EEPROM (Bridge REST server, or a line console); the loop runs the background and that role.
// Our own main() replaces the core's: its init() sets up Timer0 (millis), Timers 3/4 and the ADC for
// analogWrite/analogRead, none of which the crawler uses; only the USB device start is kept.
#include <Arduino.h>
#include "app.h"
#include "config.h"
#include "hal.h"
#include "imu.h"
#include "link.h"
#include "server.h"
#include "servo.h"
#include "sonar.h"

static bool serial1_console;

static int16_t usb_read(void) { return Serial.available() > 0 ? Serial.read() : -1; }
// NOTE: CDC drops the bytes at once when no host has opened the port; a host that opened it and does
// not read costs up to 250 ms per chunk (USB_Send's timeout), so the watchdog is petted per chunk.
static void usb_write(const uint8_t *b, uint16_t n) {
  hal_wdt_pet();
  Serial.write(b, n);
}

static void start(void) {
  servo_init();
  imu_init();
  sonar_reset();
  Serial.begin(115200);
  serial1_console = app_stored_console() == 1;
  app_init(usb_read, usb_write, serial1_console);
  if (serial1_console) {
    hal_uart_begin(BRIDGE_BAUD);
  } else {
    link_init();
    link_set_idle(app_background);
    server_init(app_exec, app_rest_done);
  }
}

int main(void) {
  hal_init();  // NOTE: first: the core's delay() used by USBDevice.attach() runs on Timer1
  sei();
  USBDevice.attach();
  start();
  for (;;) {
    app_background();
    if (serial1_console) app_poll_serial1();
    else server_poll();
  }
}
