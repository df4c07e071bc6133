// app: the command executor (what each command does) and the background work; main.cpp only
// wires it to the Arduino core's USB Serial and to the Serial1 role chosen at start-up.
#pragma once
#include <stdint.h>
#include <stdbool.h>
#include "console.h"
#include "exec.h"

#define EEPROM_CONSOLE_MAGIC 0xA0  // EEPROM_CONSOLE_ADDR holds MAGIC | mode

// The USB console reads and writes through these (main.cpp: the core's Serial); Serial1 is read
// as a console only through app_poll_serial1(), when main chose that role.
void app_init(int16_t (*usb_read)(void), void (*usb_write)(const uint8_t *, uint16_t), bool serial1_is_console);
void app_poll_serial1(void);
uint8_t app_stored_console(void);   // CONSOLE mode kept in EEPROM (0 when unset)
// The ExecFn of every line source (see exec.h): parse, the busy rule, run, reply or error.
uint16_t app_exec(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r);
bool app_rest_done(Reply *r);       // the server's DeferredFn: a REST MOVE has ended
// Polls the gait, sends a finished MOVE's reply to the console that asked, serves the USB console.
// Runs from loop() and from inside every link wait, so nothing here may use the link.
void app_background(void);
