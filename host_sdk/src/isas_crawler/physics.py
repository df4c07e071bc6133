"""The physical world: HC-SR04 acoustics (acoustics.py), walking errors (walking.py) and the z gyro's errors
(GyroErrors), one object for SimCrawler, `crawler sim` and the twin's world.

`Physics()` is everything on; `Physics.ideal()` is the world of earlier sessions (the nearest wall point in the
cone plus the calibration's Gaussian noise; the profile's Gaussian step), kept for tests that need it and for the
side-by-side figures; `Physics().without("ghosts", "slips")` switches effects off one at a time
(`crawler sim --physics-off ghosts,slips`, `--ideal`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import acoustics
from .limits import IMU_YAW_PERIOD_MS
from .acoustics import AcousticScene, SonarPhysics
from . import walking
from .walking import GaitBias, Walker, WalkingErrors, surface_seed

GYRO_EFFECTS = ("gyro", "gyro_scale")  # the gyro's errors all off; its scale error only (offset, noise kept)
EFFECTS = acoustics.EFFECTS + walking.EFFECTS + GYRO_EFFECTS
SONAR_STREAM = 0x50A2  # the sonar's random stream [seed, SONAR_STREAM], apart from the walk's draws
WALK_STREAM = 0x3A1C
GYRO_BIAS_STREAM = 0x6B10  # the gyro's per-run offset, its wander and the scale error
GYRO_NOISE_STREAM = 0x6B11  # the seed of the twin's per-sample gyro noise (the rig draws it)
GYRO_SESSION_STREAM = 0x6B13  # another session's offset and sensitivity change: [seed, GYRO_SESSION_STREAM, session]


@dataclass(frozen=True)
class GyroErrors:
    """The MPU-6050's z gyro as a run meets it (InvenSense PS-MPU-6000A rev 3.4, ±250 °/s: zero-rate output
    tolerance ±20 °/s, its variation over temperature ±20 °/s from -40 to 85 °C, sensitivity tolerance ±3 %, rate
    noise spectral density 0.005 °/s/√Hz, total RMS noise 0.05 °/s at DLPF_CFG 2, 100 Hz): the zero-rate offset
    (ZRO) of the part, which the firmware does not remove, so the SDK must measure it at rest
    (motion_model.GyroZero); it wanders as the servos warm the board; a scale error; and white rate noise in every
    sample. The firmware writes no CONFIG register, so the digital low-pass filter stays at its reset value
    DLPF_CFG 0 (register map rev 4.2: gyro bandwidth 256 Hz, output rate 8 kHz): one sample's noise is
    noise_density · √bandwidth_hz (0.08 °/s), and the firmware's samples 10 ms apart are independent. Offset and
    scale stay for the run, so every movement's summed turn is off the same way. The filter's motion model
    (motion_model.GYRO_TURN_SIGMA, 0.3°) takes what is left as an independent error per movement; the world does
    not. The switch "gyro" turns them off (the reading is the true rate or turn plus independent noise, the ideal
    world's gyro); "gyro_scale" only the scale error (scale_sigma 0: the offset, its wander and the noise stay, and
    every other draw of the run is the same). The twin plays the same model per sample in the rig's MPU-6050 (rig `gyro_errors`)."""
    offset_sigma: float = math.radians(1.0)  # rad/s: the part's ZRO, N(0, σ) a run (typical parts, not the ±20 max)
    offset_walk: float = math.radians(0.002)  # rad/s per √s: the ZRO's wander (warming)
    offset_drift: float = 0.0  # rad/s per s: a steady drift of the ZRO on top (a board warming at a steady pace)
    scale_sigma: float = 0.01  # the part's scale error, 1 + N(0, σ)
    # the sensitivity's change between two sessions of the same part (a calibration and a run: the datasheet's
    # ±2 % over -40…85 °C is 0.016 %/°C, rooms some 5 °C apart)
    session_scale_sigma: float = 0.001
    noise_density: float = math.radians(0.005)  # rad/s/√Hz: the rate noise's spectral density (datasheet)
    bandwidth_hz: float = 256.0  # the DLPF's bandwidth at DLPF_CFG 0, the firmware's (reset) setting

    @property
    def sample_sigma(self) -> float:
        """rad/s: the white noise of one sample of the z rate (the noise density over the DLPF's bandwidth)."""
        return self.noise_density * math.sqrt(self.bandwidth_hz)


class Gyro:
    """One run's z gyro (GyroErrors): a sample at rest reads offset + white noise; a movement's summed turn is
    true · (1 + scale) + ∫ offset dt + the samples' noise as the firmware sums them; the offset walks with time.
    The seed is the part's (the robot's): its scale error and, in session 0 (a run), its offset. Another session of
    the same part (session >= 1: `crawler calibrate gyro` before the run, calibrate.calibrate_gyro_in_world) has a
    zero-rate offset of its own and its sensitivity moved by session_scale_sigma (the day's temperature)."""

    def __init__(self, errors: GyroErrors | None, seed=None, session: int = 0):
        self.errors = errors
        seeded = isinstance(seed, (int, np.integer))
        self.rng = np.random.default_rng([int(seed), GYRO_BIAS_STREAM] if seeded else None)
        self.offset = float(self.rng.normal(0.0, errors.offset_sigma)) if errors else 0.0  # rad/s
        self.scale = float(self.rng.normal(0.0, errors.scale_sigma)) if errors else 0.0
        self.session = int(session)
        if self.session and errors:
            day = np.random.default_rng([int(seed), GYRO_SESSION_STREAM, self.session] if seeded else None)
            self.offset = float(day.normal(0.0, errors.offset_sigma))
            self.scale += float(day.normal(0.0, errors.session_scale_sigma))
        # the seed of the twin's per-sample noise in the rig (its own stream: the draws above stay as they were)
        self.noise_seed = int(np.random.default_rng([int(seed), GYRO_NOISE_STREAM] if seeded else None)
                              .integers(0, 2 ** 63))

    @property
    def sample_sigma(self) -> float:
        """rad/s: one sample's white noise (0 for the ideal gyro)."""
        return self.errors.sample_sigma if self.errors else 0.0

    def advance(self, duration_s: float) -> float:
        """Let duration_s pass: the offset walks on. Returns the offset's integral over that time (rad)."""
        if self.errors is None or duration_s <= 0:
            return 0.0
        walked = (self.offset + self.errors.offset_drift * duration_s
                  + self.errors.offset_walk * math.sqrt(duration_s) * float(self.rng.normal()))
        integral = 0.5 * (self.offset + walked) * duration_s
        self.offset = walked
        return integral

    def read(self, rng) -> float:
        """One sample of the z rate at rest (rad/s): the offset plus a sample's noise, drawn from rng."""
        return self.offset + self.sample_sigma * float(rng.standard_normal())

    def measure(self, turn: float, duration_s: float, rng=None) -> float:
        """The turn (rad) of a movement as the firmware sums the z rate over duration_s: the true turn through the
        scale error, plus the offset's integral, plus (rng given) the noise of its samples IMU_YAW_PERIOD_MS apart,
        each held for its period: N(0, sample_sigma² · period · duration)."""
        summed = turn * (1.0 + self.scale) + self.advance(duration_s)
        if rng is not None and self.sample_sigma > 0 and duration_s > 0:
            period = IMU_YAW_PERIOD_MS / 1000.0
            summed += self.sample_sigma * math.sqrt(period * duration_s) * float(rng.standard_normal())
        return summed


@dataclass(frozen=True)
class Physics:
    """Which physics the world has: sonar None = the ideal cone cast, walking None = the profile's Gaussian,
    gyro None = the measured turn is the true one plus independent noise."""
    sonar: SonarPhysics | None = field(default_factory=SonarPhysics)
    walking: WalkingErrors | None = field(default_factory=WalkingErrors)
    gyro: GyroErrors | None = field(default_factory=GyroErrors)

    @classmethod
    def ideal(cls) -> "Physics":
        return cls(None, None, None)

    @property
    def is_ideal(self) -> bool:
        return self.sonar is None and self.walking is None and self.gyro is None

    def without(self, *effects) -> "Physics":
        """These effects off (names of acoustics.EFFECTS, walking.EFFECTS and GYRO_EFFECTS)."""
        bad = [e for e in effects if e not in EFFECTS]
        if bad:
            raise ValueError(f"unknown physical effect(s) {', '.join(bad)}; known: {', '.join(EFFECTS)}")
        s = [e for e in effects if e in acoustics.EFFECTS]
        w = [e for e in effects if e in walking.EFFECTS]
        gyro = None if "gyro" in effects or self.gyro is None else (
            dataclasses.replace(self.gyro, scale_sigma=0.0) if "gyro_scale" in effects else self.gyro)
        return Physics(self.sonar.without(*s) if self.sonar and s else self.sonar,
                       self.walking.without(*w) if self.walking and w else self.walking, gyro)

    def describe(self) -> str:
        if self.is_ideal:
            return "ideal"
        off = [e for e in acoustics.EFFECTS if self.sonar is None or not getattr(self.sonar, e)]
        off += [e for e in walking.EFFECTS if self.walking is None or not getattr(self.walking, e)]
        off += ["gyro"] if self.gyro is None else (["gyro_scale"] if self.gyro.scale_sigma == 0 else [])
        return "physical" + (f" without {', '.join(off)}" if off else "")


def physics_from_options(ideal: bool = False, off=None) -> Physics:
    """The world a command line asks for: --ideal, or the physical one less --physics-off's effects."""
    if ideal:
        return Physics.ideal()
    names = [e.strip() for e in (off or "").split(",") if e.strip()] if isinstance(off, str) else list(off or [])
    return Physics().without(*names) if names else Physics()


class WorldSonar:
    """One world's sonar: the scene's acoustics, a random stream, and which sensor fired last (crosstalk).

    readings(pose, beam, sensor, n) are n pings of one sensor at a pose, in metres as the firmware reports them
    (None: no echo). The echo list of a pose is traced once and kept until the pose changes."""

    def __init__(self, scene, phys: SonarPhysics, seed=None):
        self.phys = phys
        self.acoustic = AcousticScene.of(scene)
        self.temp_c = self.acoustic.temp_c
        self.rng = np.random.default_rng([int(seed), SONAR_STREAM] if isinstance(seed, (int, np.integer))
                                         else None)
        self.last_sensor = None
        self._cache = {}

    def echoes(self, pose, beam, want_paths=False) -> acoustics.Echoes:
        from .sim import beam_origin
        key = (tuple(float(v) for v in pose), beam)
        e = None if want_paths else self._cache.get(key)
        if e is None:
            origin, angle = beam_origin(pose, beam)
            e = acoustics.echoes(self.acoustic, origin, angle, beam.cone, self.phys, want_paths=want_paths)
            if not want_paths:
                if len(self._cache) > 64:
                    self._cache.clear()
                self._cache[key] = e
        return e

    def readings(self, pose, beam, sensor, n) -> list:
        switch = self.last_sensor is not None and self.last_sensor != sensor
        self.last_sensor = sensor
        return acoustics.pings(self.echoes(pose, beam), self.phys, self.rng, n, self.temp_c, after_switch=switch,
                               min_range=beam.min_range)


def make_walker(scene, walking: WalkingErrors, seed=None) -> Walker:
    """The walk of one run in `scene`: the surface's systematic error (walking.surface_seed) and the run's own."""
    bias = GaitBias.draw(walking, surface_seed(scene), seed)
    rng = np.random.default_rng([int(seed), WALK_STREAM] if isinstance(seed, (int, np.integer)) else None)
    return Walker(walking, bias, rng)


__all__ = ["Physics", "physics_from_options", "WorldSonar", "make_walker", "EFFECTS", "GyroErrors", "Gyro"]
