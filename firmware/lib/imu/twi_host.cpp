// twi_host: see twi_host.h.
#ifndef __AVR__
#include "twi_host.h"
#include "config.h"
#include "hal.h"
#include "twi.h"

TwiHostDevice twi_host;

void twi_host_reset(void) {
  twi_host = TwiHostDevice();
  twi_host.regs[0x75] = 0x68;
  twi_host.regs[0x6B] = 0x40;  // asleep after power-up
}

void twi_init(void) {}

static uint8_t check(uint8_t addr7) {
  twi_host.transfers++;
  if (twi_host.stuck) {
    hal_delay_us(IMU_TWI_TIMEOUT_US);  // the driver waits out its bound
    return TWI_TIMEOUT;
  }
  if (!twi_host.present || addr7 != twi_host.addr7) return TWI_NACK_ADDR;
  return TWI_OK;
}

uint8_t twi_write_reg(uint8_t addr7, uint8_t reg, uint8_t value) {
  uint8_t s = check(addr7);
  if (s == TWI_OK) twi_host.regs[reg & 0x7F] = value;
  return s;
}

uint8_t twi_read_regs(uint8_t addr7, uint8_t reg, uint8_t *buf, uint8_t n) {
  uint8_t s = check(addr7);
  if (s != TWI_OK) return s;
  for (uint8_t i = 0; i < n; i++) buf[i] = twi_host.regs[(reg + i) & 0x7F];
  return TWI_OK;
}
#endif
