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

#define GO (_BV(TWINT) | _BV(TWEN))

// Starts one bus step, waits for it and compares the status with the one it must give. NOTE: one check for
// every step (not a branch per step and outcome: about 50 B less flash).
static uint8_t step(uint8_t twcr, uint8_t want) {
  TWCR = twcr;
  uint16_t start = hal_ticks();
  while (!(TWCR & _BV(TWINT))) {
    if ((uint16_t)(hal_ticks() - start) > TWI_TIMEOUT_TICKS) {
      TWCR = 0;  // release the bus and the unit, then start afresh
      twi_init();
      return TWI_TIMEOUT;
    }
  }
  uint8_t s = TW_STATUS;
  if (s == want || (want == TW_START && s == TW_REP_START)) return TWI_OK;
  if (s == TW_MT_SLA_NACK || s == TW_MR_SLA_NACK) return TWI_NACK_ADDR;
  return s == TW_MT_DATA_NACK ? TWI_NACK_DATA : TWI_BUS_ERROR;
}

// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
static __attribute__((noinline)) uint8_t send(uint8_t byte, uint8_t want) {
  TWDR = byte;
  return step(GO, want);
}

// The STOP after a transfer (also after a refused step; a timeout has reset the unit already).
// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
static __attribute__((noinline)) uint8_t end(uint8_t result) {
  if (result == TWI_TIMEOUT) return result;
  TWCR = GO | _BV(TWSTO);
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

// START, the address to write, the register: how both transfers begin.
static uint8_t begin(uint8_t addr7, uint8_t reg) {
  uint8_t e = step(GO | _BV(TWSTA), TW_START);
  if (!e) e = send((uint8_t)(addr7 << 1), TW_MT_SLA_ACK);
  if (!e) e = send(reg, TW_MT_DATA_ACK);
  return e;
}

uint8_t twi_write_reg(uint8_t addr7, uint8_t reg, uint8_t value) {
  uint8_t e = begin(addr7, reg);
  if (!e) e = send(value, TW_MT_DATA_ACK);
  return end(e);
}

uint8_t twi_read_regs(uint8_t addr7, uint8_t reg, uint8_t *buf, uint8_t n) {
  uint8_t e = begin(addr7, reg);
  if (!e) e = step(GO | _BV(TWSTA), TW_REP_START);
  if (!e) e = send((uint8_t)((addr7 << 1) | 1), TW_MR_SLA_ACK);
  for (uint8_t i = 0; !e && i < n; i++) {
    bool last = i + 1 == n;  // the last byte is NACKed
    e = step(last ? GO : (uint8_t)(GO | _BV(TWEA)), last ? TW_MR_DATA_NACK : TW_MR_DATA_ACK);
    buf[i] = TWDR;
  }
  return end(e);
}
#endif  // __AVR__
