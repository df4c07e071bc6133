// usb_cdc: the USB console's device, a CDC-ACM function of our own on the ATmega32U4's USB unit
// (in place of the Arduino core's USBCore/CDC/PluggableUSB). Descriptors live in flash; endpoint 0
// answers only what a CDC host sends (docs/firmware.md, "USB"); every other request is stalled.
// Endpoints: 1 interrupt IN (notifications, never sent), 2 bulk OUT (host to us), 3 bulk IN.
// The 1200-baud touch (the Yun's upload path) resets into the bootloader as the core's CDC does.
#pragma once
#include <stdint.h>
#include <stdbool.h>

void usb_cdc_init(void);               // PLL, USB clock, attach; interrupts then do enumeration
int16_t usb_cdc_read(void);            // next byte from the host, -1 when none
// Sends n bytes (1..EP size - 1 = 63) as one packet; drops them while no host has the port open (DTR or RTS
// set), and after a send that timed out until the host reads again, so a host that does not read costs one
// timeout, not one per reply.
// NOTE: below 64, so no zero-length packet has to follow a full one (the console writes 32-byte chunks):
// Linux's cdc-acm reads 128 bytes at a time and would hold a reply that ends in a full packet.
void usb_cdc_write(const uint8_t *buf, uint8_t n);
