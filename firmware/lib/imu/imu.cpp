// imu: see imu.h.
#include "imu.h"
#include <stddef.h>
#include <string.h>
#include "config.h"
#include "hal.h"
#include "twi.h"

#define REG_ACCEL_XOUT_H 0x3B
#define REG_GYRO_ZOUT_H 0x47
#define REG_PWR_MGMT_1 0x6B
#define REG_WHO_AM_I 0x75
#define WHO_AM_I_VALUE 0x68
#define PWR_CLOCK_PLL_X 0x01  // awake, clocked from the X gyro (the register map's advice)

static bool awake;
// The yaw sum's state (hal_base: one pointer for all fields).
static struct {
  bool on;
  bool settling;   // the gait ended; the sum runs until end
  int16_t rate;    // the last z rate read, in 0.01 deg/s * 1.024 (see yaw_add)
  uint16_t t;      // ms (low 16 bits), when it was read
  int32_t sum;     // rate times ms: 1/1024 of 0.01 deg
  uint16_t end;    // ms (low 16 bits), when the settling ends
} yaw_state;

void imu_init(void) {
  twi_init();
  HAL_ZERO_AGAIN(awake = false; yaw_state.on = false; yaw_state.sum = 0;)
}

static uint8_t to_error(uint8_t twi) {
  if (twi == TWI_OK) return IMU_OK;
  if (twi == TWI_NACK_ADDR) return IMU_ABSENT;
  return IMU_STUCK;
}

// Scaling by a multiply with a 0.16 fixed-point factor (no division on the AVR); the arithmetic shift of a
// negative product floors, and the added half rounds to nearest. NOTE: one shift for all (the accelerometer's
// 125 / 2^11 is 4000 / 2^16 exactly), so the result is the product's high word.
// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
static __attribute__((noinline)) int16_t scale(int16_t raw, uint16_t mul) { return (int16_t)(((int32_t)raw * mul + 32768L) >> 16); }

int16_t imu_accel_mg(int16_t raw) { return scale(raw, 4000); }                 // 1000/16384 exactly
int16_t imu_gyro_cdps(int16_t raw) { return scale(raw, 50027); }              // 100/131
int16_t imu_temp_cC(int16_t raw) { return (int16_t)(scale(raw, 19275) + 3653); }  // 100/340, +36.53

static uint8_t wake(void) {
  if (awake) return IMU_OK;
  static uint8_t id;  // NOTE: static, as the buffers below: no stack frame (flash)
  uint8_t e = to_error(twi_read_regs(IMU_ADDR, REG_WHO_AM_I, &id, 1));
  if (e) return e;
  if (id != WHO_AM_I_VALUE) return IMU_BAD_ID;
  e = to_error(twi_write_reg(IMU_ADDR, REG_PWR_MGMT_1, PWR_CLOCK_PLL_X));
  if (!e) awake = true;
  return e;
}

// Reads b[n] from reg on an awake device; an error puts it back to sleep in our books, so the next
// read wakes it again (it may have been power-cycled).
static uint8_t read_awake(uint8_t reg, uint8_t *b, uint8_t n) {
  uint8_t e = wake();
  if (!e) e = to_error(twi_read_regs(IMU_ADDR, reg, b, n));
  if (e) awake = false;
  return e;
}

// The sum is kept in units that make the final conversion a shift: the rate in 0.01 deg/s times 1.024
// (YAW_RATE_MUL = 100/131 * 1.024 in 16.16) times ms is 1/1024 of 0.01 deg, so no 32-bit division.
// NOTE: the sum saturates beyond what imu_yaw_cdeg can report, at +-625 * 65536 so that the test is on the
// high half only. A piece (the time between two background calls, which the watchdog keeps below 2 s) is
// taken in 16 bits: below 65 s, a 16 x 16 multiply. Both together: about 30 B less flash than in 32 bits. The
// times themselves are kept in 16 bits too (the settling's end is compared signed: it lies < 32 s ahead).
#define YAW_RATE_MUL 51228u
#define YAW_SUM_LIMIT_HI 625
#define YAW_SUM_LIMIT ((int32_t)YAW_SUM_LIMIT_HI << 16)

static void yaw_add(uint16_t now_ms) {
  auto *y = hal_base(&yaw_state);
  int32_t s = y->sum + (int32_t)y->rate * (uint16_t)(now_ms - y->t);
  int16_t hi = (int16_t)((uint32_t)s >> 16);
  if (hi >= YAW_SUM_LIMIT_HI) s = YAW_SUM_LIMIT;
  else if (hi < -YAW_SUM_LIMIT_HI) s = -YAW_SUM_LIMIT;
  y->sum = s;
  y->t = now_ms;
}

static void yaw_sample(uint16_t now_ms) {
  yaw_add(now_ms);
  static uint8_t b[2];
  hal_base(&yaw_state)->rate =
      read_awake(REG_GYRO_ZOUT_H, b, 2) ? 0 : scale((int16_t)((uint16_t)b[0] << 8 | b[1]), YAW_RATE_MUL);
}

void imu_yaw_start(uint32_t now_ms) {
  auto *y = hal_base(&yaw_state);
  y->rate = 0;
  y->t = now_ms;
  yaw_sample(now_ms);
  y->sum = 0;
  y->on = true;
  y->settling = false;
}

void imu_yaw_poll(uint32_t now_ms) {
  auto *y = hal_base(&yaw_state);
  if (!y->on) return;
  uint16_t now = (uint16_t)now_ms;
  if (y->settling && (int16_t)(now - y->end) >= 0) {
    yaw_add(y->end);  // the last piece ends where the settling does
    y->on = false;
  } else if ((uint16_t)(now - y->t) >= IMU_YAW_PERIOD_MS) {
    yaw_sample(now);
  }
}

void imu_yaw_stop(uint32_t now_ms) {
  auto *y = hal_base(&yaw_state);
  if (!y->on || y->settling) return;
  y->settling = true;
  y->end = (uint16_t)(now_ms + IMU_YAW_SETTLE_MS);
}

int16_t imu_yaw_cdeg(void) {
  int32_t c = (hal_base(&yaw_state)->sum + 512) >> 10;  // to 0.01 deg, to nearest (an arithmetic shift: halves round up)
  return c > 32767 ? 32767 : c < -32767 ? -32767 : (int16_t)c;
}

uint8_t imu_read(ImuReading *out) {
  static uint8_t b[14];
  uint8_t e = read_awake(REG_ACCEL_XOUT_H, b, sizeof b);
  if (e) return e;
  // NOTE: one loop over a table, not seven inlined 32-bit multiplies (about 150 B less flash).
  static const uint16_t mul[7] PROGMEM = {4000, 4000, 4000, 19275, 50027, 50027, 50027};
  // The registers come as accel x y z, temperature, gyro x y z; each value goes straight to its field (the byte
  // offset of the field in ImuReading, whose fields are int16_t one after another: no copy through a local array).
  static_assert(sizeof(ImuReading) == 8 * sizeof(int16_t), "imu: ImuReading is eight int16_t");
  static const uint8_t field[7] PROGMEM = {offsetof(ImuReading, ax_mg), offsetof(ImuReading, ay_mg),
                                           offsetof(ImuReading, az_mg), offsetof(ImuReading, temp_cC),
                                           offsetof(ImuReading, gx_cdps), offsetof(ImuReading, gy_cdps),
                                           offsetof(ImuReading, gz_cdps)};
  for (uint8_t i = 0; i < 7; i++) {
    int16_t raw = (int16_t)((uint16_t)b[2 * i] << 8 | b[2 * i + 1]);
    int16_t v = scale(raw, pgm_read_word(&mul[i]));
    memcpy((uint8_t *)out + pgm_read_byte(&field[i]), &v, sizeof v);
  }
  out->temp_cC = (int16_t)(out->temp_cC + 3653);
  out->yaw_cdeg = imu_yaw_cdeg();
  return IMU_OK;
}
