// twi_avr: the ATmega32U4 TWI unit, polled; see twi.h.
#ifdef __AVR__
#include <avr/io.h>
#include <util/twi.h>
#include "config.h"
#include "hal.h"
#include "twi.h"

#define TWI_TIMEOUT_TICKS ((uint16_t)(IMU_TWI_TIMEOUT_US * (uint32_t)HAL_TICKS_PER_US))

void twi_init(void) {
  PORTD |= _BV(0) | _BV(1);  // weak pull-ups on SCL/SDA, as Wire does
  TWSR = 0;
  TWBR = (uint8_t)((F_CPU / IMU_TWI_HZ - 16) / 2);
  TWCR = _BV(TWEN);
}

// Starts one bus step and waits for it; returns the TWI status or 0xFF on timeout.
static uint8_t step(uint8_t twcr) {
  TWCR = twcr;
  uint16_t start = hal_ticks();
  while (!(TWCR & _BV(TWINT))) {
    if ((uint16_t)(hal_ticks() - start) > TWI_TIMEOUT_TICKS) {
      TWCR = 0;  // release the bus and the unit, then start afresh
      twi_init();
      return 0xFF;
    }
  }
  return TW_STATUS;
}

static uint8_t stop(uint8_t result) {
  TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWSTO);
  uint16_t start = hal_ticks();
  while (TWCR & _BV(TWSTO)) {
    if ((uint16_t)(hal_ticks() - start) > TWI_TIMEOUT_TICKS) {
      TWCR = 0;
      twi_init();
      return TWI_TIMEOUT;
    }
  }
  return result;
}

static uint8_t begin(uint8_t sla, uint8_t reg) {
  uint8_t s = step(_BV(TWINT) | _BV(TWSTA) | _BV(TWEN));
  if (s == 0xFF) return TWI_TIMEOUT;
  if (s != TW_START && s != TW_REP_START) return stop(TWI_BUS_ERROR);
  TWDR = sla;
  s = step(_BV(TWINT) | _BV(TWEN));
  if (s == 0xFF) return TWI_TIMEOUT;
  if (s == TW_MT_SLA_NACK) return stop(TWI_NACK_ADDR);
  if (s != TW_MT_SLA_ACK) return stop(TWI_BUS_ERROR);
  TWDR = reg;
  s = step(_BV(TWINT) | _BV(TWEN));
  if (s == 0xFF) return TWI_TIMEOUT;
  if (s != TW_MT_DATA_ACK) return stop(TWI_NACK_DATA);
  return TWI_OK;
}

uint8_t twi_write_reg(uint8_t addr7, uint8_t reg, uint8_t value) {
  uint8_t r = begin((uint8_t)(addr7 << 1), reg);
  if (r != TWI_OK) return r;
  TWDR = value;
  uint8_t s = step(_BV(TWINT) | _BV(TWEN));
  if (s == 0xFF) return TWI_TIMEOUT;
  return stop(s == TW_MT_DATA_ACK ? TWI_OK : TWI_NACK_DATA);
}

uint8_t twi_read_regs(uint8_t addr7, uint8_t reg, uint8_t *buf, uint8_t n) {
  uint8_t r = begin((uint8_t)(addr7 << 1), reg);
  if (r != TWI_OK) return r;
  uint8_t s = step(_BV(TWINT) | _BV(TWSTA) | _BV(TWEN));
  if (s == 0xFF) return TWI_TIMEOUT;
  if (s != TW_REP_START) return stop(TWI_BUS_ERROR);
  TWDR = (uint8_t)((addr7 << 1) | 1);
  s = step(_BV(TWINT) | _BV(TWEN));
  if (s == 0xFF) return TWI_TIMEOUT;
  if (s == TW_MR_SLA_NACK) return stop(TWI_NACK_ADDR);
  if (s != TW_MR_SLA_ACK) return stop(TWI_BUS_ERROR);
  for (uint8_t i = 0; i < n; i++) {
    bool last = i + 1 == n;
    s = step(last ? (_BV(TWINT) | _BV(TWEN)) : (_BV(TWINT) | _BV(TWEN) | _BV(TWEA)));
    if (s == 0xFF) return TWI_TIMEOUT;
    if (s != (last ? TW_MR_DATA_NACK : TW_MR_DATA_ACK)) return stop(TWI_BUS_ERROR);
    buf[i] = TWDR;
  }
  return stop(TWI_OK);
}
#endif  // __AVR__
