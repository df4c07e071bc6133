// hal_avr_pins: direct port access for a config.h pin number; every macro folds to one sbi/cbi/sbis.
#pragma once
#include <avr/io.h>
#include "config.h"

#define HAL_PORT_OF(pin) \
  (CONFIG_PIN_PORT(pin) == 'B' ? &PORTB : CONFIG_PIN_PORT(pin) == 'C' ? &PORTC : \
   CONFIG_PIN_PORT(pin) == 'D' ? &PORTD : CONFIG_PIN_PORT(pin) == 'E' ? &PORTE : &PORTF)
#define HAL_DDR_OF(pin) \
  (CONFIG_PIN_PORT(pin) == 'B' ? &DDRB : CONFIG_PIN_PORT(pin) == 'C' ? &DDRC : \
   CONFIG_PIN_PORT(pin) == 'D' ? &DDRD : CONFIG_PIN_PORT(pin) == 'E' ? &DDRE : &DDRF)
#define HAL_PIN_OF(pin) \
  (CONFIG_PIN_PORT(pin) == 'B' ? &PINB : CONFIG_PIN_PORT(pin) == 'C' ? &PINC : \
   CONFIG_PIN_PORT(pin) == 'D' ? &PIND : CONFIG_PIN_PORT(pin) == 'E' ? &PINE : &PINF)
// Data-space address of a pin's PORT register (avr/iom32u4.h: PORTB 0x25 .. PORTF 0x31), for tables.
#define HAL_PORT_ADDR(pin) \
  ((uint8_t)(CONFIG_PIN_PORT(pin) == 'B' ? 0x25 : CONFIG_PIN_PORT(pin) == 'C' ? 0x28 : \
             CONFIG_PIN_PORT(pin) == 'D' ? 0x2B : CONFIG_PIN_PORT(pin) == 'E' ? 0x2E : 0x31))
#define HAL_MASK_OF(pin) ((uint8_t)(1u << CONFIG_PIN_BIT(pin)))

#define HAL_SET(pin) (*HAL_PORT_OF(pin) |= HAL_MASK_OF(pin))
#define HAL_CLR(pin) (*HAL_PORT_OF(pin) &= (uint8_t)~HAL_MASK_OF(pin))
#define HAL_OUTPUT(pin) (*HAL_DDR_OF(pin) |= HAL_MASK_OF(pin))
#define HAL_INPUT(pin) (*HAL_DDR_OF(pin) &= (uint8_t)~HAL_MASK_OF(pin))
#define HAL_READ(pin) ((*HAL_PIN_OF(pin) & HAL_MASK_OF(pin)) != 0)
