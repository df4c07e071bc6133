/* crt_avr: the start-up code in place of avr-libc's crtatmega32u4.o (linked with -nostartfiles, see
 * platformio.ini): a vector table that ends at the last vector the firmware uses (USART1_RX, 25) instead of
 * all 43, which saves 17 * 4 = 68 B of flash, and the same start-up as avr-libc's (r1 = 0, SREG = 0, the
 * stack at RAMEND, the .init sections, then main).
 * NOTE: an ISR for a vector beyond the table fails the link with "multiple definition of __vector_N" (they
 * are defined here), so no handler can be dropped silently; move the end of the table to use one.
 * The official atmelavr platform (env:yun) builds without this file: ISAS_OWN_CRT is defined by yun_debian only.
 */
#if defined(__AVR__) && defined(ISAS_OWN_CRT)
#include <avr/io.h>

#define LAST_VECTOR 25  /* USART1_RX_vect_num */
#if USART1_RX_vect_num != LAST_VECTOR
#error "crt_avr.S: the table ends at USART1_RX on the ATmega32U4"
#endif

  .macro vec n
  .weak __vector_\n
  .set __vector_\n, __bad_interrupt
  jmp __vector_\n
  .endm

  .macro absent n
  .global __vector_\n
  .set __vector_\n, __bad_interrupt
  .endm

  .section .vectors, "ax", @progbits
  .global __vectors
  .func __vectors
__vectors:
  jmp __init
  vec 1
  vec 2
  vec 3
  vec 4
  vec 5
  vec 6
  vec 7
  vec 8
  vec 9
  vec 10
  vec 11
  vec 12
  vec 13
  vec 14
  vec 15
  vec 16
  vec 17
  vec 18
  vec 19
  vec 20
  vec 21
  vec 22
  vec 23
  vec 24
  vec 25
  .endfunc
  absent 26
  absent 27
  absent 28
  absent 29
  absent 30
  absent 31
  absent 32
  absent 33
  absent 34
  absent 35
  absent 36
  absent 37
  absent 38
  absent 39
  absent 40
  absent 41
  absent 42

  /* An interrupt without a handler restarts, as avr-libc's __bad_interrupt does. */
  .text
  .global __bad_interrupt
  .func __bad_interrupt
__bad_interrupt:
  jmp __vectors
  .endfunc

  .section .init0, "ax", @progbits
  .weak __init
__init:

  .section .init2, "ax", @progbits
  clr r1
  out _SFR_IO_ADDR(SREG), r1
  ldi r28, lo8(RAMEND)
  ldi r29, hi8(RAMEND)
  out _SFR_IO_ADDR(SPH), r29
  out _SFR_IO_ADDR(SPL), r28

  /* NOTE: a call, so main's return address holds RAMEND-1..RAMEND as with avr-libc (usb_cdc's touch keeps
   * the bootloader key's backup there); main never returns. */
  .section .init9, "ax", @progbits
  call main
1:
  rjmp 1b
#endif
