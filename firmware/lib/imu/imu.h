// imu: the MPU-6050 at IMU_ADDR. Woken on first use (it powers up asleep), then one 14-byte burst
// read per request, scaled to mg, 0.01 deg/s and 0.01 degC (default full scales: 2 g, 250 deg/s).
#pragma once
#include <stdint.h>
#include "reply.h"

void imu_init(void);
uint8_t imu_read(ImuReading *out);  // ERR_NONE, ERR_IMU_ABSENT, ERR_IMU_STUCK or ERR_IMU_BAD_ID
// Scaling of raw register values (exposed for tests).
int16_t imu_accel_mg(int16_t raw);
int16_t imu_gyro_cdps(int16_t raw);
int16_t imu_temp_cC(int16_t raw);
