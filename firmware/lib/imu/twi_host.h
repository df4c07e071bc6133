// twi_host: the host side of twi.h for native tests, an MPU-6050-like register file with faults.
#pragma once
#ifndef __AVR__
#include <stdint.h>

struct TwiHostDevice {
  uint8_t addr7 = 0x68;
  bool present = true;     // false: the address is not acknowledged
  bool stuck = false;      // the bus never completes (SDA held low)
  uint8_t regs[128] = {};
  uint32_t transfers = 0;
};

extern TwiHostDevice twi_host;
void twi_host_reset(void);  // present, awake registers cleared, WHO_AM_I 0x68, PWR_MGMT_1 0x40
#endif
