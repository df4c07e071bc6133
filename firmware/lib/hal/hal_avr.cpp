// hal_avr: the ATmega32U4 implementation of hal.h.
#ifdef __AVR__
#include "hal.h"
#include "hal_avr_pins.h"
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include <util/atomic.h>

// NOTE: .noinit survives a reset; MCUSR must be read before anything clears it.
static uint8_t reset_flags __attribute__((section(".noinit")));
static uint16_t wdt_marker __attribute__((section(".noinit")));
#define WDT_MARKER_MAGIC 0xD06Eu

extern "C" void hal_save_reset(void) __attribute__((naked, used, section(".init3")));
extern "C" void hal_save_reset(void) {
  reset_flags = MCUSR;
  MCUSR = 0;
  wdt_disable();  // a watchdog reset leaves it running with the shortest period
}

// The first timeout only interrupts: note it, the second resets.
ISR(WDT_vect) { wdt_marker = WDT_MARKER_MAGIC; }

#if WATCHDOG_TIMEOUT_MS == 15
#define WDT_PERIOD WDTO_15MS
#elif WATCHDOG_TIMEOUT_MS == 30
#define WDT_PERIOD WDTO_30MS
#elif WATCHDOG_TIMEOUT_MS == 60
#define WDT_PERIOD WDTO_60MS
#elif WATCHDOG_TIMEOUT_MS == 120
#define WDT_PERIOD WDTO_120MS
#elif WATCHDOG_TIMEOUT_MS == 250
#define WDT_PERIOD WDTO_250MS
#elif WATCHDOG_TIMEOUT_MS == 500
#define WDT_PERIOD WDTO_500MS
#elif WATCHDOG_TIMEOUT_MS == 1000
#define WDT_PERIOD WDTO_1S
#elif WATCHDOG_TIMEOUT_MS == 2000
#define WDT_PERIOD WDTO_2S
#elif WATCHDOG_TIMEOUT_MS == 4000
#define WDT_PERIOD WDTO_4S
#else
#define WDT_PERIOD WDTO_8S
#endif
#define WDT_BITS (_BV(WDIE) | _BV(WDE) | (WDT_PERIOD & 7) | ((WDT_PERIOD & 8) ? _BV(WDP3) : 0))

static void wdt_arm(void) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    wdt_reset();
    WDTCSR = _BV(WDCE) | _BV(WDE);
    WDTCSR = WDT_BITS;
  }
}

#define MS_TICKS (1000u * HAL_TICKS_PER_US)
static volatile uint32_t ms_count;

void hal_init(void) {
  if (wdt_marker == WDT_MARKER_MAGIC) reset_flags |= HAL_RESET_WATCHDOG;
  wdt_marker = 0;
  // Both muxes inhibited before anything else can drive a sensor.
  HAL_SET(TRIG_MUX_INH_PIN); HAL_OUTPUT(TRIG_MUX_INH_PIN);
  HAL_SET(ECHO_MUX_INH_PIN); HAL_OUTPUT(ECHO_MUX_INH_PIN);
  HAL_CLR(MUX_SEL_A_PIN); HAL_OUTPUT(MUX_SEL_A_PIN);
  HAL_CLR(MUX_SEL_B_PIN); HAL_OUTPUT(MUX_SEL_B_PIN);
  HAL_CLR(SONAR_TRIG_PIN); HAL_OUTPUT(SONAR_TRIG_PIN);
  HAL_CLR(SONAR_ECHO_PIN); HAL_INPUT(SONAR_ECHO_PIN);
  // Timer1 free-running at F_CPU/8 (0.5 us), whatever the bootloader left in it. Compare B ticks
  // the millisecond count (the core's Timer0 millis() is not linked).
  TCCR1A = 0;
  TCCR1C = 0;
  TCCR1B = _BV(CS11);
  OCR1B = (uint16_t)(TCNT1 + MS_TICKS);
  TIFR1 = 0xFF;
  TIMSK1 = _BV(OCIE1B);
  wdt_arm();
}

// NOTE: 2000 ticks apart and absolute, so a late ISR (servo spin, USB) never loses time. In assembly: OCR1B +=
// MS_TICKS (the low byte read first, the high byte written first, as the 16-bit registers want), then the 32-bit
// count + 1 byte by byte (subi/sbci 0xFF add the carry on), with two registers saved instead of nine (-20 B).
ISR(TIMER1_COMPB_vect, ISR_NAKED) {
  asm volatile(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "lds r24, %[ocr_l]\n\t"
      "lds r25, %[ocr_h]\n\t"
      "subi r24, lo8(-(%[step]))\n\t"
      "sbci r25, hi8(-(%[step]))\n\t"
      "sts %[ocr_h], r25\n\t"
      "sts %[ocr_l], r24\n\t"
      "lds r24, %[ms]\n\t"
      "subi r24, 0xFF\n\t"
      "sts %[ms], r24\n\t"
      "lds r24, %[ms]+1\n\t"
      "sbci r24, 0xFF\n\t"
      "sts %[ms]+1, r24\n\t"
      "lds r24, %[ms]+2\n\t"
      "sbci r24, 0xFF\n\t"
      "sts %[ms]+2, r24\n\t"
      "lds r24, %[ms]+3\n\t"
      "sbci r24, 0xFF\n\t"
      "sts %[ms]+3, r24\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "reti\n\t"
      :
      : [ocr_l] "n"(_SFR_MEM_ADDR(OCR1BL)), [ocr_h] "n"(_SFR_MEM_ADDR(OCR1BH)), [step] "n"(MS_TICKS),
        [ms] "i"(&ms_count));
}

uint32_t hal_millis(void) {
  uint32_t v;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = ms_count; }
  return v;
}

uint16_t hal_ticks(void) {
  uint16_t t;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = TCNT1; }
  return t;
}

void hal_delay_us(uint16_t us) {
  uint16_t start = hal_ticks();
  uint16_t span = (uint16_t)(us * HAL_TICKS_PER_US);
  while ((uint16_t)(hal_ticks() - start) < span) {
  }
}

static volatile bool rebooting;

void hal_reboot(bool on) {
  rebooting = on;
  if (on) {
    wdt_enable(WDTO_120MS);  // reset only, no interrupt first
    wdt_reset();  // NOTE: 120 ms from now; simavr 1.6 keeps the old period until the next WDR
  } else {
    wdt_arm();
  }
}

void hal_wdt_pet(void) {
  if (rebooting) return;
  wdt_reset();
  if (!(WDTCSR & _BV(WDIE))) wdt_arm();  // the interrupt fired once: arm it again
}

// NOTE: each case folds to one sbi/cbi, which is atomic against the servo ISR on the same port.
void hal_write(HalSignal s, bool high) {
  switch (s) {
    case HAL_TRIG: if (high) HAL_SET(SONAR_TRIG_PIN); else HAL_CLR(SONAR_TRIG_PIN); break;
    case HAL_SEL_A: if (high) HAL_SET(MUX_SEL_A_PIN); else HAL_CLR(MUX_SEL_A_PIN); break;
    case HAL_SEL_B: if (high) HAL_SET(MUX_SEL_B_PIN); else HAL_CLR(MUX_SEL_B_PIN); break;
    case HAL_TRIG_INH: if (high) HAL_SET(TRIG_MUX_INH_PIN); else HAL_CLR(TRIG_MUX_INH_PIN); break;
    case HAL_ECHO_INH: if (high) HAL_SET(ECHO_MUX_INH_PIN); else HAL_CLR(ECHO_MUX_INH_PIN); break;
    default: break;
  }
}

bool hal_echo(void) { return HAL_READ(SONAR_ECHO_PIN); }

void hal_capture_arm(bool rising) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (rising) TCCR1B |= _BV(ICES1); else TCCR1B &= (uint8_t)~_BV(ICES1);
    TIFR1 = _BV(ICF1);  // NOTE: changing the edge may set ICF1; clear it after
  }
}

bool hal_capture_get(uint16_t *ticks) {
  if (!(TIFR1 & _BV(ICF1))) return false;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { *ticks = ICR1; }
  return true;
}

// ---- Serial1 ----
#define UART_RX_SIZE 128  // power of two; holds a whole K reply (64 data bytes + 6 of framing) and more
static volatile uint8_t uart_rx[UART_RX_SIZE];
static volatile uint8_t uart_head, uart_tail;

// In assembly: the byte read first (that clears RXC1), kept unless the ring is full; four registers saved
// instead of seven (-14 B).
static_assert(UART_RX_SIZE == 128, "hal_avr: the RX ISR wraps the ring index with andi 0x7F");
ISR(USART1_RX_vect, ISR_NAKED) {
  asm volatile(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "push r30\n\t"
      "push r31\n\t"
      "lds r25, %[udr]\n\t"
      "lds r30, %[head]\n\t"
      "mov r24, r30\n\t"
      "subi r24, 0xFF\n\t"
      "andi r24, 0x7F\n\t"
      "lds r31, %[tail]\n\t"
      "cp r24, r31\n\t"
      "breq 1f\n\t"
      "ldi r31, 0\n\t"
      "subi r30, lo8(-(%[ring]))\n\t"
      "sbci r31, hi8(-(%[ring]))\n\t"
      "st Z, r25\n\t"
      "sts %[head], r24\n\t"
      "1: pop r31\n\t"
      "pop r30\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "reti\n\t"
      :
      : [udr] "n"(_SFR_MEM_ADDR(UDR1)), [head] "i"(&uart_head), [tail] "i"(&uart_tail), [ring] "i"(uart_rx));
}

void hal_uart_begin(uint32_t baud) {
  UCSR1B = 0;
  UCSR1A |= _BV(U2X1);  // NOTE: read-modify-write keeps UDRE1 as it is (simavr stores a written 0)
  uint16_t ubrr = (uint16_t)((F_CPU / 8 + baud / 2) / baud - 1);
  UBRR1H = (uint8_t)(ubrr >> 8);
  UBRR1L = (uint8_t)ubrr;
  UCSR1C = _BV(UCSZ11) | _BV(UCSZ10);  // 8N1
  uart_head = uart_tail = 0;
  UCSR1B = _BV(RXEN1) | _BV(TXEN1) | _BV(RXCIE1);
}

int16_t hal_uart_read(void) {
  if (uart_head == uart_tail) return -1;
  uint8_t b = uart_rx[uart_tail];
  uart_tail = (uint8_t)((uart_tail + 1) & (UART_RX_SIZE - 1));
  return b;
}

void hal_uart_put(uint8_t b) {
  // Bounded: one byte takes 40 us at 250 kbaud; a UART that never frees its buffer cannot hang us.
  uint16_t start = hal_ticks();
  while (!(UCSR1A & _BV(UDRE1)) && (uint16_t)(hal_ticks() - start) < 200 * HAL_TICKS_PER_US) {
  }
  UDR1 = b;
  // NOTE: the last byte is still in the shift register; replies are read after that anyway.
}

void hal_uart_write(const uint8_t *buf, uint16_t len) {
  while (len--) hal_uart_put(*buf++);
}

void hal_uart_flush_rx(void) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { uart_tail = uart_head; }
}

uint8_t hal_eeprom_read(uint16_t addr) { return eeprom_read_byte((const uint8_t *)addr); }

bool hal_eeprom_write(uint16_t addr, uint8_t value) {
  eeprom_update_byte((uint8_t *)addr, value);
  return eeprom_read_byte((const uint8_t *)addr) == value;
}

uint8_t hal_reset_flags(void) { return reset_flags; }

extern char __heap_start;
extern char *__brkval;
uint16_t hal_free_ram(void) {
  char here;
  char *end = __brkval ? __brkval : &__heap_start;
  return (uint16_t)(&here - end);
}
#endif  // __AVR__
