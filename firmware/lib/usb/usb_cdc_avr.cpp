// usb_cdc_avr: see usb_cdc.h; the requests and descriptors are explained in docs/firmware.md ("USB"),
// with the sections of the USB 2.0 and CDC 1.2 (PSTN) specifications they follow.
#ifdef __AVR__
#include "usb_cdc.h"
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <string.h>
#include "config.h"
#include "hal.h"

#define EP0_SIZE 64
#define EP_ACM 1   // interrupt IN, notifications (never sent)
#define EP_RX 2    // bulk OUT
#define EP_TX 3    // bulk IN
#define EP_DATA_SIZE 64

// UECFG0X: type in bits 7:6 (0 control, 2 bulk, 3 interrupt), direction in bit 0 (1 IN).
// UECFG1X: size in bits 6:4 (8 << n bytes), one bank, ALLOC.
#define CFG1_64 (_BV(EPSIZE1) | _BV(EPSIZE0) | _BV(ALLOC))
#define CFG1_16 (_BV(EPSIZE0) | _BV(ALLOC))

// The USB unit's device and endpoint registers (UDCON 0xE0 .. UEBCLX 0xF2) through one pointer, where a function
// uses several: each access is then ldd/std with a displacement (2 B) instead of lds/sts (4 B).
#define USB_REGS() hal_base(&UDCON)
#define REG(u, r) ((u)[&(r) - &UDCON])

#define LE16(v) (uint8_t)((v) & 0xFF), (uint8_t)((v) >> 8)

// USB 2.0 table 9-8; class 2 (CDC) at device level, so no interface association is needed.
static const uint8_t device_desc[18] PROGMEM = {
    18, 1, LE16(0x0200), 0x02, 0, 0, EP0_SIZE, LE16(USB_VID), LE16(USB_PID), LE16(0x0100), 1, 2, 0, 1};

// USB 2.0 tables 9-10, 9-12, 9-13 and CDC 1.2 / PSTN 1.2 (header, call management, ACM, union).
#define CONFIG_LEN 67
static const uint8_t config_desc[CONFIG_LEN] PROGMEM = {
    9, 2, LE16(CONFIG_LEN), 2, 1, 0, 0x80, 250,        // 2 interfaces, bus powered, 500 mA
    9, 4, 0, 0, 1, 0x02, 0x02, 0x00, 0,                // interface 0: communication, ACM, no AT protocol
    5, 0x24, 0x00, LE16(0x0120),                        // header, CDC 1.20
    5, 0x24, 0x01, 0x00, 1,                             // call management: none, data interface 1
    4, 0x24, 0x02, 0x02,                                // ACM: line coding and control line state
    5, 0x24, 0x06, 0, 1,                                // union: master 0, slave 1
    7, 5, 0x80 | EP_ACM, 0x03, LE16(16), 64,            // interrupt IN, 16 B, every 64 ms
    9, 4, 1, 0, 2, 0x0A, 0, 0, 0,                       // interface 1: data
    7, 5, EP_RX, 0x02, LE16(EP_DATA_SIZE), 0,           // bulk OUT
    7, 5, 0x80 | EP_TX, 0x02, LE16(EP_DATA_SIZE), 0};   // bulk IN

static const uint8_t lang_desc[4] PROGMEM = {4, 3, LE16(0x0409)};  // English (US)
// String descriptors as they go on the wire (USB 2.0 table 9-16): length, type 3, UTF-16LE text (C++11 u"").
// NOTE: bLength leaves out the literal's terminating 0, which is stored but never sent.
#define STRING_DESC(name, text) \
  static const struct { uint8_t length, type; char16_t text_[sizeof(u"" text) / 2]; } name PROGMEM = \
      {sizeof(u"" text), 3, u"" text}
#if USB_VID == 0x2341
STRING_DESC(manufacturer, "Arduino LLC");  // what the Arduino core reports for this VID
#else
STRING_DESC(manufacturer, USB_MANUFACTURER);
#endif
STRING_DESC(product, USB_PRODUCT);

// GET_DESCRIPTOR's answers: wValue (type << 8 | index), where, how long.
struct Descriptor {
  uint16_t value;
  const void *data;
  uint8_t length;
};
static const Descriptor descriptors[] PROGMEM = {
    {0x0100, device_desc, sizeof device_desc},        {0x0200, config_desc, sizeof config_desc},
    {0x0300, lang_desc, sizeof lang_desc},            {0x0301, &manufacturer, sizeof manufacturer - 2},
    {0x0302, &product, sizeof product - 2}};

// CDC line coding (PSTN 1.2 table 17): rate (LE32), stop bits, parity, data bits. The rate means nothing
// to us except the 1200-baud touch; the host reads back what it set.
static uint8_t line_coding[7] = {LE16(57600), 0, 0, 0, 0, 8};
static uint8_t line_state;   // SET_CONTROL_LINE_STATE: bit 0 DTR, bit 1 RTS
static volatile bool configured;
static bool tx_stalled;      // a send timed out: drop until the host reads again

// ---- endpoint 0 -------------------------------------------------------------------------------------
// Waits for a UEINTX bit; false when abort bits come first (a new SETUP, or the host ended the data stage)
// or after about 65,000 polls (tens of ms: a host answers within a frame).
static bool ep0_wait(uint8_t want, uint8_t abort) {
  for (uint16_t n = 1; n; n++) {
    uint8_t i = UEINTX;
    if (i & abort) return false;
    if (i & want) return true;
  }
  return false;
}

static uint8_t in_left;    // bytes the host still accepts in this data stage (wLength)
static uint8_t in_packet;  // bytes in the current packet

static bool ep0_put(uint8_t b) {
  if (!in_left) return true;
  if (!in_packet && !ep0_wait(_BV(TXINI), _BV(RXSTPI) | _BV(RXOUTI))) return false;
  UEDATX = b;
  in_left--;
  if (++in_packet == EP0_SIZE) {
    in_packet = 0;
    UEINTX = (uint8_t)~_BV(TXINI);
  }
  return true;
}

// n bytes from flash.
static void ep0_put_flash(const uint8_t *p, uint8_t n) {
  while (n-- && ep0_put(pgm_read_byte(p++))) {
  }
}

// Ends an IN data stage: the partial packet, or a zero-length one when the host asked for more than
// a whole number of packets held (USB 2.0 section 5.5.3).
static void ep0_in_end(void) {
  if (in_packet || in_left) {
    if (!in_packet && !ep0_wait(_BV(TXINI), _BV(RXSTPI) | _BV(RXOUTI))) return;
    UEINTX = (uint8_t)~_BV(TXINI);
  }
}

// Status stage of a request without data (or after OUT data): a zero-length IN packet.
static bool ep0_status(void) {
  if (!ep0_wait(_BV(TXINI), _BV(RXSTPI))) return false;
  UEINTX = (uint8_t)~_BV(TXINI);
  return true;
}

// UECFG0X, UECFG1X of endpoints 1-3 (SET_CONFIGURATION 1).
static_assert(EP_ACM == 1 && EP_RX == 2 && EP_TX == 3, "usb: ep_config is indexed by endpoint - 1");
static const uint8_t ep_config[3][2] PROGMEM = {
    {_BV(EPTYPE1) | _BV(EPTYPE0) | _BV(EPDIR), CFG1_16},  // 1: interrupt IN
    {_BV(EPTYPE1), CFG1_64},                               // 2: bulk OUT
    {_BV(EPTYPE1) | _BV(EPDIR), CFG1_64}};                 // 3: bulk IN

static void configure(uint8_t ep, uint8_t cfg0, uint8_t cfg1) {
  UENUM = ep;
  UECONX = _BV(EPEN);
  UECFG0X = cfg0;
  UECFG1X = cfg1;
}

// The bootloader looks for this key after a watchdog reset (Arduino core, CDC.cpp: the same place and
// the same backup of the word it overwrites).
#define MAGIC_KEY 0x7777
#define NEW_LUFA_SIGNATURE 0xDCFB
static void touch_check(void) {
  uint16_t *key = pgm_read_word(FLASHEND - 1) == NEW_LUFA_SIGNATURE ? (uint16_t *)(RAMEND - 1) : (uint16_t *)0x0800;
  uint16_t *backup = (uint16_t *)(RAMEND - 1);  // main()'s return address: main never returns
  uint32_t rate;
  memcpy(&rate, line_coding, sizeof rate);  // dwDTERate, little-endian as the AVR
  if (rate == USB_TOUCH_BAUD && !(line_state & 1)) {
    if (key != backup && *key != MAGIC_KEY) *backup = *key;
    *key = MAGIC_KEY;
    hal_reboot(true);
  } else if (*key == MAGIC_KEY) {  // DTR rose again: the host only wiggled it
    hal_reboot(false);
    *key = key != backup ? *backup : 0;
  }
}

struct Setup {
  uint8_t type, request, value_lo, value_hi, index_lo, index_hi, length_lo, length_hi;
};

// One SETUP on endpoint 0 (USENUM = 0); returns false to stall.
static bool __attribute__((noinline)) ep0_setup(void) {
  Setup s;
  uint8_t *p = (uint8_t *)&s;
  for (uint8_t i = 0; i < sizeof s; i++) p[i] = UEDATX;
  // NOTE: RXOUTI too: the status stage of the last control read (the host's zero-length OUT) set it, and
  // nothing else clears it on the chip (simavr's SETUP does, so the tests cannot see this).
  UEINTX = (uint8_t) ~(_BV(RXSTPI) | _BV(RXOUTI));
  in_left = s.length_hi ? 255 : s.length_lo;
  in_packet = 0;
  uint8_t rq = s.request;
  if (s.type & 0x40) return false;  // vendor requests
  if (s.type & 0x20) {              // class requests (CDC, to interface 0)
    if (rq == 0x21) {               // GET_LINE_CODING
      for (uint8_t i = 0; i < sizeof line_coding; i++) ep0_put(line_coding[i]);
    } else if (rq == 0x20) {        // SET_LINE_CODING: 7 bytes of OUT data, then the status stage
      if (!ep0_wait(_BV(RXOUTI), _BV(RXSTPI))) return true;
      for (uint8_t i = 0; i < sizeof line_coding; i++) line_coding[i] = UEDATX;
      UEINTX = (uint8_t)~_BV(RXOUTI);
      if (ep0_status()) touch_check();
      return true;
    } else if (rq == 0x22) {        // SET_CONTROL_LINE_STATE: DTR, RTS
      line_state = s.value_lo;
      if (ep0_status()) touch_check();
      return true;
    } else {
      return false;                 // SEND_BREAK, ...
    }
  } else {
    switch (rq) {                   // standard requests (USB 2.0 section 9.4), any recipient
      case 0:                       // GET_STATUS: bus powered, no remote wake-up; not halted
        ep0_put(0);
        ep0_put(0);
        break;
      case 1:                       // CLEAR_FEATURE, SET_FEATURE: acknowledged, nothing to change
      case 3:
        return ep0_status();
      case 5:                       // SET_ADDRESS: takes effect after the status stage (section 9.4.6)
        UDADDR = s.value_lo & 0x7F;
        if (ep0_status() && ep0_wait(_BV(TXINI), _BV(RXSTPI))) UDADDR |= _BV(ADDEN);
        return true;
      case 6: {                     // GET_DESCRIPTOR
        // NOTE: a device qualifier (a full-speed device stalls it), other speed, ...: not in the table.
        uint16_t value = (uint16_t)(s.value_hi << 8 | s.value_lo);
        const Descriptor *d = descriptors;
        while (pgm_read_word(&d->value) != value)
          if (++d == descriptors + sizeof descriptors / sizeof descriptors[0]) return false;
        ep0_put_flash((const uint8_t *)pgm_read_ptr(&d->data), pgm_read_byte(&d->length));
        break;
      }
      case 8:                       // GET_CONFIGURATION
        ep0_put(configured);
        break;
      case 9:                       // SET_CONFIGURATION
        if (s.value_lo > 1) return false;
        configured = false;
        if (s.value_lo) {
          for (uint8_t ep = EP_ACM; ep <= EP_TX; ep++)
            configure(ep, pgm_read_byte(&ep_config[ep - 1][0]), pgm_read_byte(&ep_config[ep - 1][1]));
          UERST = 0x7E;             // reset the FIFOs of endpoints 1-6
          UERST = 0;
          UENUM = 0;
          tx_stalled = false;
          configured = true;
        }
        return ep0_status();
      default:
        return false;               // SET_DESCRIPTOR, GET/SET_INTERFACE (one setting only), ...
    }
  }
  ep0_in_end();
  return true;
}

// Enumeration runs here. NOTE: the handler runs with interrupts on (endpoint 0's interrupt masked
// meanwhile), so a control transfer never delays a servo edge or a Serial1 byte; UENUM is restored
// because the main loop may be in the middle of an endpoint access.
ISR(USB_COM_vect) {
  uint8_t ep = UENUM;
  UENUM = 0;
  if (UEINTX & _BV(RXSTPI)) {
    UEIENX = 0;
    sei();
    if (!ep0_setup()) UECONX = _BV(STALLRQ) | _BV(EPEN);  // cleared by the next SETUP
    cli();
    UENUM = 0;
    UEIENX = _BV(RXSTPE);
  }
  UENUM = ep;
}

// End of a bus reset: endpoint 0 afresh, the device unconfigured (USB 2.0 section 9.1.1.3).
ISR(USB_GEN_vect) {
  uint8_t flags = UDINT;
  UDINT = 0;
  if (flags & _BV(EORSTI)) {
    uint8_t ep = UENUM;
    configured = false;
    configure(0, 0, CFG1_64);
    UEIENX = _BV(RXSTPE);
    UENUM = ep;
  }
}

void usb_cdc_init(void) {
  UHWCON = _BV(UVREGE);                 // the pads' 3.3 V regulator
  USBCON = _BV(USBE) | _BV(FRZCLK);
  PLLCSR = _BV(PINDIV);                 // 16 MHz crystal / 2 into the PLL (48 MHz out)
  PLLCSR = _BV(PINDIV) | _BV(PLLE);
  uint16_t start = hal_ticks();
  while (!(PLLCSR & _BV(PLOCK)) && (uint16_t)(hal_ticks() - start) < 10000u * HAL_TICKS_PER_US) {
  }
  USBCON = _BV(USBE) | _BV(OTGPADE);    // clock on, VBUS pad on
  UDCON = 0;                            // attach, full speed
  UDIEN = _BV(EORSTE);
}

int16_t usb_cdc_read(void) {
  if (!configured) return -1;
  int16_t c = -1;
  volatile uint8_t *u = USB_REGS();
  REG(u, UENUM) = EP_RX;
  if (REG(u, UEINTX) & _BV(RXOUTI)) {
    if (REG(u, UEBCLX)) c = REG(u, UEDATX);
    if (!REG(u, UEBCLX)) REG(u, UEINTX) = (uint8_t) ~(_BV(RXOUTI) | _BV(FIFOCON));  // bank empty: give it back
  }
  return c;
}

void usb_cdc_write(const uint8_t *buf, uint8_t n) {
  if (!n || !configured || !line_state) return;  // no host has the port open: CDC drops the output
  UENUM = EP_TX;
  if (!(UEINTX & _BV(TXINI))) {  // the last packet is not taken yet
    if (tx_stalled) return;
    uint16_t start = (uint16_t)hal_millis();
    while (!(UEINTX & _BV(TXINI))) {
      if ((uint16_t)((uint16_t)hal_millis() - start) >= USB_TX_TIMEOUT_MS || !configured) {
        tx_stalled = true;
        return;
      }
    }
  }
  tx_stalled = false;
  while (n--) UEDATX = *buf++;
  UEINTX = (uint8_t) ~(_BV(TXINI) | _BV(FIFOCON));  // send the packet
}
#endif  // __AVR__
