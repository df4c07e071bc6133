// hal: every register and pin access of the firmware, behind plain functions.
// hal_avr.cpp implements them on the ATmega32U4; hal_host.cpp on the host with a simulated
// clock and pins (see hal_host.h) so the modules above run unchanged in native tests.
#pragma once
#include <stdint.h>
#include <stdbool.h>

// Named signals; the pins behind them come from config.h.
enum HalSignal : uint8_t {
  HAL_TRIG,       // sonar trigger (COM of the trigger mux)
  HAL_SEL_A,      // mux select A
  HAL_SEL_B,      // mux select B
  HAL_TRIG_INH,   // trigger mux INHIBIT (high = all channels off)
  HAL_ECHO_INH,   // echo mux INHIBIT
  HAL_SIGNAL_COUNT
};

#define HAL_TICKS_PER_US 2  // Timer1 runs at F_CPU/8 = 2 MHz

void hal_init(void);                 // pins to safe levels (both muxes inhibited), Timer1 free-running
uint32_t hal_millis(void);
uint16_t hal_ticks(void);            // Timer1 count, wraps every 32.768 ms
void hal_delay_us(uint16_t us);      // busy wait on Timer1
void hal_wdt_pet(void);
// true: reset through the watchdog in about 120 ms (pets are ignored meanwhile); false: cancel that.
void hal_reboot(bool on);

void hal_write(HalSignal s, bool high);
bool hal_echo(void);                 // level on the echo input
// Echo edge capture (Timer1 input capture on ICP1): arm for one edge, then poll.
void hal_capture_arm(bool rising);
bool hal_capture_get(uint16_t *ticks);

// Serial1 (the Bridge or the second console): interrupt-driven receive, polled send.
void hal_uart_begin(uint32_t baud);
int16_t hal_uart_read(void);         // -1 when nothing is buffered
void hal_uart_write(const uint8_t *buf, uint16_t len);
void hal_uart_put(uint8_t b);          // one byte (what hal_uart_write does for each)
void hal_uart_flush_rx(void);

uint8_t hal_eeprom_read(uint16_t addr);
bool hal_eeprom_write(uint16_t addr, uint8_t value);  // false when the byte does not read back

uint8_t hal_reset_flags(void);       // MCUSR as saved before main()
uint16_t hal_free_ram(void);         // bytes between the heap/bss end and the stack

// Bits of hal_reset_flags() (MCUSR layout); HAL_RESET_WATCHDOG_NOTED is set when the
// watchdog interrupt saw a hang before the reset (the bootloader may clear MCUSR).
#define HAL_RESET_POWER 0x01
#define HAL_RESET_EXTERNAL 0x02
#define HAL_RESET_BROWNOUT 0x04
#define HAL_RESET_WATCHDOG 0x08
#define HAL_RESET_JTAG 0x10
#define HAL_RESET_USB 0x20

// A module's state as one static struct reached through hal_base(&state): the compiler no longer knows the
// address, so every field is read and written through a pointer register with a displacement (ldd/std, 2 B on
// the AVR) instead of with its absolute address (lds/sts, 4 B each). NOTE: the flash it saves is measured per
// module in docs/firmware.md.
template <typename T>
static inline T *hal_base(T *p) {
  __asm__("" : "+r"(p));
  return p;
}

// Start-up state. On the AVR every *_init function runs once, from main()'s start-up, right after the C runtime
// cleared .bss: a static that starts at zero needs no store there (each costs 4 B of flash). The host's tests call
// the init functions again to start afresh, so on the host HAL_ZERO_AGAIN(statements) runs its statements.
#ifdef __AVR__
#define HAL_ZERO_AGAIN(...)
#else
#define HAL_ZERO_AGAIN(...) __VA_ARGS__
#endif

// avr-gcc's -mcall-prologues saves the call-saved registers through one shared routine (__prologue_saves__, about
// 14 B per function instead of 4 B per register for push and pop) only when the registers a function uses form one
// run up to r17 (and it has a stack frame or more than six of them); a function whose registers happen to leave a
// gap gets the long push/pop sequence. HAL_SAVE_ALL(), first in such a function, marks r2..r17 as used, so that it
// gets the shared routine (an empty asm that clobbers them: no instruction). NOTE: up to 16 B more stack a call.
#ifdef __AVR__
#define HAL_SAVE_ALL()                                                                                              \
  __asm__ volatile("" ::: "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "r12", "r13", "r14", "r15", \
                   "r16", "r17")
#else
#define HAL_SAVE_ALL()
#endif

// Portable helpers: atomic blocks (main loop vs. ISR) and tables kept in flash.
#ifdef __AVR__
#include <avr/pgmspace.h>
#include <util/atomic.h>
#define HAL_ATOMIC ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
#else
#define HAL_ATOMIC
#define PROGMEM
#define PSTR(s) (s)
#define pgm_read_byte(p) (*(const uint8_t *)(p))
#define pgm_read_word(p) (*(const uint16_t *)(p))
#define pgm_read_dword(p) (*(const uint32_t *)(p))
#define pgm_read_ptr(p) (*(void *const *)(p))
#endif
