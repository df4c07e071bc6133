"""The calibration: the file (gait profiles, sonar noise, beams, gait geometry) and the servos of config.h.

What was measured on the robot lives in the calibration file (isas_crawler/data/calibration.json, or
$ISAS_CALIBRATION); what the firmware was built with (servo limits, trims, directions, frame and ramp) comes from
`limits`, generated from config.h, so the SDK always computes pulses as the firmware does.
"""
from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from . import limits
from .jsonfile import read_json

DEFAULT_CALIBRATION = Path(__file__).resolve().parent / "data" / "calibration.json"
CALIBRATION_ENV = "ISAS_CALIBRATION"

PROFILE_NAMES = ("forward", "backward", "turn_left", "turn_right", "step_left", "step_right")


@dataclass(frozen=True)
class Beam:
    """One range sensor beam in the body frame (metres, radians CCW); cone is the full opening angle."""
    x: float
    y: float
    angle: float
    cone: float
    max_range: float
    min_range: float = 0.02


_CONE = math.radians(15.0)
SONAR_BEAMS: tuple[Beam, ...] = (
    Beam(0.07, 0.0, 0.0, _CONE, 2.0),
    Beam(0.0, 0.05, math.pi / 2, _CONE, 2.0),
    Beam(-0.07, 0.0, math.pi, _CONE, 2.0),
    Beam(0.0, -0.05, -math.pi / 2, _CONE, 2.0),
)


@dataclass(frozen=True)
class SonarNoise:
    """Range-dependent sonar noise, sigma(r) = sigma0 + k·r (metres); the report measured spread growing with r."""
    sigma0: float
    k: float

    def sigma(self, r):
        import numpy as np
        s = self.sigma0 + self.k * np.asarray(r, dtype=float)
        return float(s) if s.ndim == 0 else s

    def sample(self, r, rng):
        """Noisy reading(s) of true range(s) r; never negative."""
        import numpy as np
        r = np.asarray(r, dtype=float)
        noisy = r + rng.standard_normal(r.shape) * (self.sigma0 + self.k * r)
        noisy = np.maximum(noisy, 0.0)
        return float(noisy) if noisy.ndim == 0 else noisy


@dataclass(frozen=True)
class MotionProfile:
    """A named gait: the MOVE arguments (big_foot, front_foot, back_foot, min_height, max_height, count) and the
    measured step's mean and covariance."""
    name: str
    move: tuple[int, int, int, int, int, int]
    mean: tuple[float, float, float]
    cov: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class GaitGeometry:
    """How servo percentages become body motion (docs/gait.md): strokes in metres per percent, foot offsets."""
    big_stroke: float = 0.001    # big foot tip travel along body x per % of servo 0
    front_stroke: float = 0.0008  # front foot tip travel along body y per % of servo 2
    back_stroke: float = 0.0008   # back foot tip travel along body y per % of servo 3
    front_x: float = 0.08         # Lf: front foot at body x = +Lf
    back_x: float = 0.08          # Lb: back foot at body x = -Lb (the origin is midway, so Lf = Lb)


@dataclass(frozen=True)
class ServoCal:
    """One servo's pulse calibration as in config.h: limits, centre trim, direction (+1: 0 % = min_us)."""
    min_us: int
    max_us: int
    trim_us: int = 0
    dir: int = 1

    @property
    def centre_us(self) -> int:
        return (self.min_us + self.max_us) // 2 + self.trim_us  # integer division as the C code does

    def to_pct(self, us):
        """Pulse width(s) to position %, the inverse of to_us: piecewise linear through 0 % = one end,
        50 % = the trimmed centre, 100 % = the other end (DIR picks which end is 0 %)."""
        import numpy as np
        us = np.asarray(us, dtype=float)
        lo, hi, c = self.min_us, self.max_us, self.centre_us
        p = np.where(us <= c, 50.0 * (us - lo) / (c - lo), 50.0 + 50.0 * (us - c) / (hi - c))
        p = 100.0 - p if self.dir < 0 else p
        return float(p) if p.ndim == 0 else p

    def to_us(self, pct) -> int:
        """Position % to pulse width as the firmware's servo_half_pct_to_us computes it (half-percent steps
        exactly, with its rounded division by 100); other positions interpolated and rounded."""
        half = min(max(2.0 * float(pct), 0.0), 200.0)
        if self.dir < 0:
            half = 200.0 - half
        lo, hi, c = self.min_us, self.max_us, self.centre_us
        if half.is_integer():
            h = int(half)
            div100 = lambda x: ((x + 50) * 10486) >> 20  # the firmware's multiply-and-shift x / 100
            return lo + div100((c - lo) * h) if h <= 100 else c + div100((hi - c) * (h - 100))
        return int(round(lo + (c - lo) * half / 100 if half <= 100 else c + (hi - c) * (half - 100) / 100))


@dataclass(frozen=True)
class ServoTiming:
    frame_s: float = limits.SERVO_FRAME_US / 1e6
    max_speed_us_per_frame: int = limits.SERVO_MAX_SPEED_US_PER_FRAME


# The servos as the firmware was built (config.h through the generated limits module).
FIRMWARE_SERVOS: tuple[ServoCal, ...] = tuple(
    ServoCal(getattr(limits, f"SERVO{i}_MIN_US"), getattr(limits, f"SERVO{i}_MAX_US"),
             getattr(limits, f"SERVO{i}_TRIM_US"), getattr(limits, f"SERVO{i}_DIR")) for i in range(limits.SERVO_COUNT))


# The z gyro's sensitivity tolerance before calibration (MPU-6050 datasheet PS-MPU-6000A rev 3.4: ±3 % at 25 °C,
# taken as 2σ): the scale error an uncalibrated part may have.
GYRO_SCALE_TOLERANCE = 0.015


@dataclass(frozen=True)
class GyroCalibration:
    """The z gyro's scale error as `crawler calibrate gyro` measured it (calibrate.fit_gyro): the firmware's summed
    turn is the true one times 1 + scale (plus the zero-rate offset, which the SDK measures at rest on every run:
    motion_model.GyroZero); scale_sigma is the fit's standard error. The default, no calibration: scale 0 with the
    datasheet's tolerance (GYRO_SCALE_TOLERANCE). motion_model.GyroZero divides every corrected turn by 1 + scale."""
    scale: float = 0.0
    scale_sigma: float = GYRO_SCALE_TOLERANCE

    def __post_init__(self):
        if not (math.isfinite(self.scale) and abs(self.scale) < 0.2):
            raise CalibrationError(f"gyro.scale: expected a number within +-0.2, got {self.scale!r}")
        if not (math.isfinite(self.scale_sigma) and self.scale_sigma >= 0):
            raise CalibrationError(f"gyro.scale_sigma: expected a number >= 0, got {self.scale_sigma!r}")

    @property
    def calibrated(self) -> bool:
        return self != GyroCalibration()


@dataclass(frozen=True)
class Calibration:
    profiles: dict[str, MotionProfile]
    sonar_noise: SonarNoise
    beams: tuple[Beam, ...]
    gait: GaitGeometry = field(default_factory=GaitGeometry)
    servos: tuple[ServoCal, ...] = FIRMWARE_SERVOS
    timing: ServoTiming = field(default_factory=ServoTiming)
    gyro: GyroCalibration = field(default_factory=lambda: GyroCalibration())


class CalibrationError(ValueError):
    """Calibration input that is missing something or holds a bad value: the robot's calibration file, or the
    ceiling camera's (its file, too few boards found, an unreadable image; track.camera)."""


# ---- the calibration file ----------------------------------------------------------------------------

def _floats(value, n, where):
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{where}: expected {n} numbers, got {value!r}") from e
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise CalibrationError(f"{where}: expected {n} finite numbers, got {value!r}")
    return out


def _profile(name, d):
    where = f"profiles.{name}"
    if not isinstance(d, dict):
        raise CalibrationError(f"{where}: expected an object")
    try:
        move = tuple(int(v) for v in d["move"])
        mean = _floats(d["mean"], 3, f"{where}.mean")
        cov = tuple(_floats(row, 3, f"{where}.cov") for row in d["cov"])
    except KeyError as e:
        raise CalibrationError(f"{where}: missing {e.args[0]!r}") from e
    if len(move) != 6 or len(cov) != 3:
        raise CalibrationError(f"{where}: move needs 6 integers and cov 3 rows")
    import numpy as np
    c = np.array(cov)
    if not np.allclose(c, c.T) or np.linalg.eigvalsh(c).min() < -1e-12:
        raise CalibrationError(f"{where}.cov: not a symmetric positive semi-definite matrix")
    return MotionProfile(name, move, mean, cov)


def _gyro(d) -> "GyroCalibration":
    """The file's optional "gyro" object ({"scale": ..., "scale_sigma": ...}; absent: uncalibrated)."""
    if d is None:
        return GyroCalibration()
    if not isinstance(d, dict):
        raise CalibrationError('calibration: gyro: expected an object {"scale": ..., "scale_sigma": ...}')
    unknown = sorted(set(d) - {"scale", "scale_sigma"})
    if unknown:
        raise CalibrationError(f"calibration: gyro: unknown key(s) {', '.join(unknown)}")
    try:
        return GyroCalibration(**{k: float(v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"calibration: gyro: bad value ({e})") from e


def calibration_from_dict(d: dict, servos: tuple[ServoCal, ...] = FIRMWARE_SERVOS,
                          timing: ServoTiming | None = None) -> Calibration:
    """Build a Calibration from the file's JSON object; the servos are the firmware's (config.h) unless given."""
    try:
        profiles = {name: _profile(name, p) for name, p in d["profiles"].items()}
        noise = SonarNoise(float(d["sonar_noise"]["sigma0"]), float(d["sonar_noise"]["k"]))
        beams = tuple(Beam(float(b["x"]), float(b["y"]), float(b["angle"]), float(b["cone"]),
                           float(b["max_range"]), float(b.get("min_range", 0.02))) for b in d["beams"])
        gait = GaitGeometry(**{k: float(v) for k, v in d.get("gait", {}).items()})
    except KeyError as e:
        raise CalibrationError(f"calibration: missing key {e.args[0]!r}") from e
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"calibration: bad value ({e})") from e
    gyro = _gyro(d.get("gyro"))
    missing = [n for n in PROFILE_NAMES if n not in profiles]
    if missing:
        raise CalibrationError(f"calibration: profiles missing: {', '.join(missing)}")
    if len(beams) != limits.SONAR_COUNT:
        raise CalibrationError(f"calibration: expected {limits.SONAR_COUNT} beams")
    return Calibration(profiles, noise, beams, gait, tuple(servos), timing or ServoTiming(), gyro)


def calibration_path(path=None) -> Path:
    return Path(path or os.environ.get(CALIBRATION_ENV) or DEFAULT_CALIBRATION)


def load_calibration(path=None) -> Calibration:
    """Load the calibration file (default: $ISAS_CALIBRATION, else isas_crawler/data/calibration.json)."""
    return calibration_from_dict(read_json(calibration_path(path), CalibrationError))


def calibration_to_dict(cal: Calibration, base: dict | None = None) -> dict:
    """The file's JSON object for cal; keys of base that the SDK does not know are kept."""
    d = dict(base or {})
    d["profiles"] = {n: {"move": list(p.move), "mean": list(p.mean), "cov": [list(r) for r in p.cov]}
                     for n, p in cal.profiles.items()}
    d["sonar_noise"] = {"sigma0": cal.sonar_noise.sigma0, "k": cal.sonar_noise.k}
    d["beams"] = [{"x": b.x, "y": b.y, "angle": b.angle, "cone": b.cone, "max_range": b.max_range,
                   "min_range": b.min_range} for b in cal.beams]
    g = cal.gait
    d["gait"] = {"big_stroke": g.big_stroke, "front_stroke": g.front_stroke, "back_stroke": g.back_stroke,
                 "front_x": g.front_x, "back_x": g.back_x}
    if cal.gyro.calibrated:  # an uncalibrated gyro writes no key: the file stays as it was
        d["gyro"] = {"scale": cal.gyro.scale, "scale_sigma": cal.gyro.scale_sigma}
    else:
        d.pop("gyro", None)
    return d


def calibration_json(d: dict) -> str:
    """JSON text with every list of plain numbers on one line."""
    text = json.dumps(d, indent=1)
    return re.sub(r"\[[-+0-9.eE,\s]*\]", lambda m: re.sub(r"\s+", "", m.group(0)).replace(",", ", "), text) + "\n"


def save_calibration(cal: Calibration, path=None) -> Path:
    """Write cal to path (default as load_calibration), keeping unknown keys of an existing file."""
    p = calibration_path(path)
    try:
        base = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        base = {}
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(calibration_json(calibration_to_dict(cal, base)))
    tmp.replace(p)  # atomic: a crash never leaves half a file
    return p


_DEFAULT: Calibration | None = None


def default_calibration() -> Calibration:
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_calibration()
    return _DEFAULT


