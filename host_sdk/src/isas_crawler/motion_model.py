"""The motion model: a gait profile's step as a random draw, and what the IMU's summed z rate tells about it.

A profile's measured step (calibration file: mean and covariance, docs/gait.md) is drawn per particle by the
filter and per movement by the simulated crawler; both go through `sample_motion`.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from .calibration import GYRO_SCALE_TOLERANCE, MotionProfile
from .kinematics import compose
from .limits import IMU_YAW_SETTLE_MS

# The heading change of one movement as the IMU's z gyro, integrated over the movement, would measure it: an
# assumed standard deviation, not a measured one. MPU-6050 at ±250 °/s: rate noise 0.005 °/s/√Hz (0.01° over a
# 4 s gait), a zero-rate offset left after the at-rest calibration (GyroZero) of some 0.05 °/s (0.2° over 4 s), a
# scale error of about 1 % (0.17° of a 17° turn): together about 0.3° per movement, against 1.3° (forward) to 4.6°
# (step right) of the gait's own heading spread. The firmware sums the z rate over a MOVE (IMU's yaw_cdeg,
# Crawler.imu().turn);
# SimCrawler.measured_turn simulates that sum.
GYRO_TURN_SIGMA = math.radians(0.3)
GYRO_STREAM = 11  # the gyro's noise: random stream [seed, GYRO_STREAM], apart from the world's motion draws
GYRO_REST_READS = 5  # IMU reads at rest after each scan, for the gyro's zero rate (GyroZero)
GYRO_ZERO_WINDOW = 2  # rests: a movement's zero rate is the mean of the reads at the rests just before and after it
# What moves a movement's summed turn that neither the zero rate's estimate nor the scale explains (the body's tilt
# on its legs, cross-axis sensitivity, the offset's wander within the movement): a floor under GyroZero.turn_sigma.
GYRO_TURN_FLOOR = math.radians(0.1)


class GyroZero:
    """The gyro's zero-rate offset, measured at rest, and each movement's turn corrected by it.

    The MPU-6050's zero-rate output is up to ±20 °/s off (its datasheet), and the firmware sums the raw z rate
    over a MOVE and IMU_YAW_SETTLE_MS past it: uncorrected, a 1 °/s offset adds 4° to every 4 s gait. The crawler
    stands still while it scans, so the z rate the IMU reports then is the offset (plus noise): `rest(reading)`
    takes one IMU reading at rest (readings.ImuReading, or a z rate in rad/s). The offset also wanders with time
    (the board warms; its pace is the part's and the run's, not known to the SDK), so the estimate is the mean of
    the last `window` reads only, by default GYRO_ZERO_WINDOW rests' worth: the rest before the movement and the
    one after it, read before its turn (Controller: scan, rest, then the turn), like a zero-velocity update on
    either side. `correct(turn, duration)` takes that offset's integral over the movement's duration and its
    settling off the measured turn. What is left (the reads' noise, the wander within the movement, the scale
    error) is the motion model's GYRO_TURN_SIGMA. scale: the part's scale error as `crawler calibrate gyro` measured
    it (calibration.GyroCalibration; 0: uncalibrated): the corrected turn is divided by 1 + scale. (Through session 7 the estimate was an exponential mean over 20
    rests: in the twin's physical world, whose offset wanders over the whole simulated time, it lagged the
    wander by some 0.1 °/s and the demo's heading by 9° over the route: docs/twin.md.)"""

    def __init__(self, window: int = GYRO_ZERO_WINDOW * GYRO_REST_READS, scale: float = 0.0,
                 scale_sigma: float = GYRO_SCALE_TOLERANCE):
        if int(window) < 1:
            raise ValueError(f"window must be >= 1 reading, got {window!r}")
        if not (math.isfinite(scale) and abs(scale) < 0.2):
            raise ValueError(f"scale must be a number within +-0.2, got {scale!r}")
        if not (math.isfinite(scale_sigma) and scale_sigma >= 0):
            raise ValueError(f"scale_sigma must be finite and >= 0, got {scale_sigma!r}")
        self.window = int(window)
        self.scale = float(scale)
        self.scale_sigma = float(scale_sigma)
        self._reads = collections.deque(maxlen=self.window)
        self.rate = 0.0  # rad/s: the offset's estimate (0 until a reading came)

    @classmethod
    def of(cls, calibration, **kw) -> "GyroZero":
        """The zero-rate estimate with the calibration's gyro scale (Calibration.gyro; None: the default file's)."""
        from .calibration import default_calibration
        g = (calibration or default_calibration()).gyro
        return cls(scale=g.scale, scale_sigma=g.scale_sigma, **kw)

    @property
    def n(self) -> int:
        """How many reads the estimate is the mean of (at most window)."""
        return len(self._reads)

    def rest(self, reading) -> None:
        """One IMU reading taken at rest (an ImuReading, or a z rate in rad/s)."""
        gz = float(reading.gyro[2]) if hasattr(reading, "gyro") else float(reading)
        if not math.isfinite(gz):
            raise ValueError(f"the z rate must be finite, got {gz!r}")
        self._reads.append(gz)
        self.rate = math.fsum(self._reads) / len(self._reads)

    def correct(self, turn: float, duration_s: float) -> float:
        """The movement's turn (rad) less the offset over the time the firmware summed it (the MOVE's duration s
        plus IMU_YAW_SETTLE_MS), through the calibrated scale: (turn - rate * T) / (1 + scale)."""
        return (turn - self.rate * self.summed_seconds(duration_s)) / (1.0 + self.scale)

    def turn_sigma(self, turn: float, duration_s: float) -> float:
        """The standard deviation of correct(turn, duration_s), from what the SDK knows: the zero rate's estimate
        (the spread of its reads at rest over √n, times the summed span), the scale's (scale_sigma times the turn:
        the datasheet's tolerance until `crawler calibrate gyro`, then the fit's), and GYRO_TURN_FLOOR. Fewer
        than two reads: GYRO_TURN_SIGMA, the assumed figure."""
        if len(self._reads) < 2:
            return GYRO_TURN_SIGMA
        spread = float(np.std(np.fromiter(self._reads, float), ddof=1))
        rate = spread / math.sqrt(len(self._reads)) * self.summed_seconds(duration_s)
        return math.sqrt(rate ** 2 + (self.scale_sigma * float(turn)) ** 2 + GYRO_TURN_FLOOR ** 2)

    @staticmethod
    def summed_seconds(duration_s: float) -> float:
        """The seconds the firmware sums the z rate over for a MOVE of duration_s: the MOVE and its settling."""
        return max(duration_s, 0.0) + IMU_YAW_SETTLE_MS / 1000.0


def _check_non_negative(obj, names) -> None:
    """Raise ValueError unless each named field of `obj` is a finite number >= 0 (a sigma, a walk's pace)."""
    for name in names:
        v = getattr(obj, name)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class GyroResidual:
    """What GyroZero leaves of the gyro's error, as the filter models it: systematic, not independent per movement.

    A movement's corrected turn g (GyroZero.correct) is the true heading change dθ through the part's scale
    error, plus the offset GyroZero's estimate misses, integrated over the movement, plus white noise:
    g = dθ (1 + scale) + rate · T + N(0, turn_sigma²). Scale and rate stay for the run (the rate wanders slowly as
    the board warms, and GyroZero's window lags it), so every movement's turn is off the same way: summed over a
    run, independent errors of GYRO_TURN_SIGMA would let the heading wander like a random walk and a scale error
    of 1 % misreads a full loop by 3.6° in one direction. FastSLAM keeps scale and rate per particle
    (FastSLAM(gyro=...)), drawn from these priors at the start, the rate walking on with the movements' time;
    each particle reads the turn through its own errors, and the scans weight the errors as they weight poses.
    scale_sigma: the sensitivity's tolerance (MPU-6050 datasheet PS-MPU-6000A rev 3.4: ±3 % at 25 °C, taken as
    2σ); rate_sigma (rad/s): the offset's estimate error at the start (GyroZero's mean of its first rests);
    rate_walk (rad/s per √s): how fast that error wanders (the offset's drift over temperature, which GyroZero's
    window follows with a lag); white_sigma (rad): a movement's own error beside them (the samples' noise summed,
    0.02° over a 4 s gait at the datasheet's 0.005 °/s/√Hz, and what else moves the sum: the body's tilt on
    its legs, cross-axis sensitivity), the filter's turn_sigma when it keeps these states."""
    scale_sigma: float = GYRO_SCALE_TOLERANCE
    rate_sigma: float = math.radians(0.02)
    rate_walk: float = math.radians(0.001)
    white_sigma: float = math.radians(0.1)

    def __post_init__(self):
        _check_non_negative(self, ("scale_sigma", "rate_sigma", "rate_walk", "white_sigma"))
        if self.scale_sigma >= 0.2:
            raise ValueError(f"scale_sigma must be < 0.2 (a scale error of 20 % is no gyro), got {self.scale_sigma!r}")


@dataclass(frozen=True)
class GaitResidual:
    """What the gait's calibration misses on this surface, as the filter models it: a systematic error of the
    walk (Roy & Thrun, "Online self-calibration for mobile robots", ICRA 1999: odometry's drift parameters as
    states the filter estimates), not independent per step. A calibration is measured on one floor with one
    battery; on another the stride is longer or shorter by a few per cent (grip, servo load, battery voltage)
    and a servo's trim makes the walk drift sideways. FastSLAM keeps per particle a translation scale 1 + s and a
    sideways drift d (metres per metre walked), drawn from these priors at the start: particle i's step has mean
    (s_i' dx, s_i' dy + d_i |(dx, dy)|, dθ), s_i' = 1 + s_i, and the scans weight them as they weight poses.
    Both walk on by *_walk per √metre walked, so a set that resampled to a few values can still follow.
    scale_sigma: the stride's error (1σ); side_sigma: the drift's (m/m)."""
    scale_sigma: float = 0.04
    side_sigma: float = 0.03
    scale_walk: float = 0.005
    side_walk: float = 0.005

    def __post_init__(self):
        _check_non_negative(self, ("scale_sigma", "side_sigma", "scale_walk", "side_walk"))
        if self.scale_sigma >= 0.3:
            raise ValueError(f"scale_sigma must be < 0.3 (a stride off by 30 % is no calibration), got "
                             f"{self.scale_sigma!r}")


def cov_sqrt(cov) -> np.ndarray:
    """A matrix L with L·Lᵀ = cov, so L·N(0, I) ~ N(0, cov)."""
    w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
    return v * np.sqrt(np.clip(w, 0.0, None))  # works for singular covariances, unlike Cholesky


def sample_motion(pose, profile: MotionProfile, rng, scale=1.0) -> np.ndarray:
    """Pose(s) after one step of profile: body step = mean + N(0, cov·scale²), then compose."""
    pose = np.asarray(pose, dtype=float)
    shape = pose.shape[:-1]
    noise = rng.standard_normal(shape + (3,)) @ cov_sqrt(profile.cov).T * scale
    return compose(pose, np.asarray(profile.mean) + noise)
