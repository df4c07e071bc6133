// imu: see imu.h.
#include "imu.h"
#include "config.h"
#include "hal.h"
#include "protocol.h"
#include "twi.h"

#define REG_ACCEL_XOUT_H 0x3B
#define REG_PWR_MGMT_1 0x6B
#define REG_WHO_AM_I 0x75
#define WHO_AM_I_VALUE 0x68
#define PWR_CLOCK_PLL_X 0x01  // awake, clocked from the X gyro (the register map's advice)

static bool awake;

void imu_init(void) {
  twi_init();
  awake = false;
}

static uint8_t to_error(uint8_t twi) {
  if (twi == TWI_OK) return ERR_NONE;
  if (twi == TWI_NACK_ADDR) return ERR_IMU_ABSENT;
  return ERR_IMU_STUCK;
}

// Scaling by multiply and shift (no division on the AVR); the arithmetic shift of a negative
// product floors, and the added half rounds to nearest.
static int16_t scale(int16_t raw, int32_t mul, uint8_t shift) {
  return (int16_t)(((int32_t)raw * mul + ((int32_t)1 << (shift - 1))) >> shift);
}

int16_t imu_accel_mg(int16_t raw) { return scale(raw, 125, 11); }                 // 1000/16384 exactly
int16_t imu_gyro_cdps(int16_t raw) { return scale(raw, 50027, 16); }              // 100/131
int16_t imu_temp_cC(int16_t raw) { return (int16_t)(scale(raw, 19275, 16) + 3653); }  // 100/340, +36.53

uint8_t imu_read(ImuReading *out) {
  uint8_t b[14];
  uint8_t e;
  if (!awake) {
    e = to_error(twi_read_regs(IMU_ADDR, REG_WHO_AM_I, b, 1));
    if (e) return e;
    if (b[0] != WHO_AM_I_VALUE) return ERR_IMU_BAD_ID;
    e = to_error(twi_write_reg(IMU_ADDR, REG_PWR_MGMT_1, PWR_CLOCK_PLL_X));
    if (e) return e;
    awake = true;
  }
  e = to_error(twi_read_regs(IMU_ADDR, REG_ACCEL_XOUT_H, b, sizeof b));
  if (e) {
    awake = false;  // wake it again next time (it may have been power-cycled)
    return e;
  }
  // NOTE: one loop over a table, not seven inlined 32-bit multiplies (about 150 B less flash).
  static const uint16_t mul[7] PROGMEM = {125, 125, 125, 19275, 50027, 50027, 50027};
  int16_t v[7];  // register order: accel x y z, temperature, gyro x y z
  for (uint8_t i = 0; i < 7; i++) {
    int16_t raw = (int16_t)((uint16_t)b[2 * i] << 8 | b[2 * i + 1]);
    v[i] = scale(raw, pgm_read_word(&mul[i]), i < 3 ? 11 : 16);
  }
  out->ax_mg = v[0];
  out->ay_mg = v[1];
  out->az_mg = v[2];
  out->temp_cC = (int16_t)(v[3] + 3653);
  out->gx_cdps = v[4];
  out->gy_cdps = v[5];
  out->gz_cdps = v[6];
  return ERR_NONE;
}
