// twi: a guarded I2C master. Every wait is bounded (IMU_TWI_TIMEOUT_US); a bus that stops
// answering resets the TWI unit and returns TWI_TIMEOUT instead of hanging the firmware.
#pragma once
#include <stdint.h>

enum TwiStatus : uint8_t { TWI_OK, TWI_NACK_ADDR, TWI_NACK_DATA, TWI_TIMEOUT, TWI_BUS_ERROR };

void twi_init(void);
uint8_t twi_write_reg(uint8_t addr7, uint8_t reg, uint8_t value);
uint8_t twi_read_regs(uint8_t addr7, uint8_t reg, uint8_t *buf, uint8_t n);  // repeated start
