"""The robot's models, shared by the simulated crawler, the twin and SLAM.

Frames (docs/gait.md): world x/y in metres, θ counter-clockwise from +x; body x forward, y left.
A body-frame step (dx, dy, dθ) is applied translation first, then rotation (`compose`). The report's printed
rotation [[cos, sin], [-sin, cos]] is the transpose of the body-to-world rotation used here.
"""
from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .jsonfile import read_json

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_CALIBRATION = PACKAGE_DIR / "data" / "calibration.json"
# host_sdk/src/isas_crawler -> repository root; config.h is the servo calibration's one source when present.
REPO_ROOT = PACKAGE_DIR.parents[2]
CONFIG_H = REPO_ROOT / "firmware" / "include" / "config.h"
CALIBRATION_ENV = "ISAS_CALIBRATION"

PROFILE_NAMES = ("forward", "backward", "turn_left", "turn_right", "step_left", "step_right")
SERVO_BIG, SERVO_HEIGHT, SERVO_FRONT, SERVO_BACK = range(4)
CARRY_HEIGHT_PCT = 50.0  # below: the big foot carries the body; at or above: the front and back feet do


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
        s = self.sigma0 + self.k * np.asarray(r, dtype=float)
        return float(s) if s.ndim == 0 else s

    def sample(self, r, rng):
        """Noisy reading(s) of true range(s) r; never negative."""
        r = np.asarray(r, dtype=float)
        noisy = r + rng.standard_normal(r.shape) * (self.sigma0 + self.k * r)
        noisy = np.maximum(noisy, 0.0)
        return float(noisy) if noisy.ndim == 0 else noisy


@dataclass(frozen=True)
class MotionProfile:
    """A named gait: the MOVE arguments (b, f, k, lo, hi, n) and the measured step's mean and covariance."""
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
    frame_s: float = 0.02
    max_speed_us_per_frame: int = 20


@dataclass(frozen=True)
class Calibration:
    profiles: dict[str, MotionProfile]
    sonar_noise: SonarNoise
    beams: tuple[Beam, ...]
    gait: GaitGeometry = field(default_factory=GaitGeometry)
    servos: tuple[ServoCal, ...] = (ServoCal(1000, 2000),) * 4
    timing: ServoTiming = field(default_factory=ServoTiming)
    source: str = ""  # where the servo numbers came from: "config.h" or "calibration file"


class CalibrationError(ValueError):
    """The calibration file is missing something or holds a bad value."""


# ---- config.h: the servo calibration's one source -------------------------------------------------------

_DEFINE = re.compile(r"^\s*#\s*define\s+([A-Z0-9_]+)\s+\(?\s*([+-]?\d+)[uUlL]*\s*\)?", re.M)


def parse_config_h(path=CONFIG_H) -> dict[str, int]:
    """Integer #defines of config.h (name -> value); empty if the file is absent."""
    try:
        text = Path(path).read_text()
    except OSError:
        return {}
    return {m.group(1): int(m.group(2)) for m in _DEFINE.finditer(text)}


def _servos_from_config(defs: dict[str, int]):
    try:
        servos = tuple(ServoCal(defs[f"SERVO{i}_MIN_US"], defs[f"SERVO{i}_MAX_US"],
                                defs.get(f"SERVO{i}_TRIM_US", 0), defs.get(f"SERVO{i}_DIR", 1)) for i in range(4))
    except KeyError:
        return None, None
    timing = ServoTiming(defs.get("SERVO_FRAME_US", 20000) / 1e6, defs.get("SERVO_MAX_SPEED_US_PER_FRAME", 20))
    return servos, timing


# ---- the calibration file ----------------------------------------------------------------------------

def _floats(value, n, where):
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: expected {n} numbers, got {value!r}") from None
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
        raise CalibrationError(f"{where}: missing {e.args[0]!r}") from None
    if len(move) != 6 or len(cov) != 3:
        raise CalibrationError(f"{where}: move needs 6 integers and cov 3 rows")
    c = np.array(cov)
    if not np.allclose(c, c.T) or np.linalg.eigvalsh(c).min() < -1e-12:
        raise CalibrationError(f"{where}.cov: not a symmetric positive semi-definite matrix")
    return MotionProfile(name, move, mean, cov)


def calibration_from_dict(d: dict, config_h=CONFIG_H) -> Calibration:
    """Build a Calibration from the file's JSON object; servo numbers come from config.h when it exists."""
    try:
        profiles = {name: _profile(name, p) for name, p in d["profiles"].items()}
        noise = SonarNoise(float(d["sonar_noise"]["sigma0"]), float(d["sonar_noise"]["k"]))
        beams = tuple(Beam(float(b["x"]), float(b["y"]), float(b["angle"]), float(b["cone"]),
                           float(b["max_range"]), float(b.get("min_range", 0.02))) for b in d["beams"])
        gait = GaitGeometry(**{k: float(v) for k, v in d.get("gait", {}).items()})
        file_servos = tuple(ServoCal(int(s["min_us"]), int(s["max_us"]), int(s.get("trim_us", 0)),
                                     int(s.get("dir", 1))) for s in d["servos"])
        file_timing = ServoTiming(float(d.get("servo_frame_us", 20000)) / 1e6,
                                  int(d.get("servo_max_speed_us_per_frame", 20)))
    except KeyError as e:
        raise CalibrationError(f"calibration: missing key {e.args[0]!r}") from None
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"calibration: bad value ({e})") from None
    missing = [n for n in PROFILE_NAMES if n not in profiles]
    if missing:
        raise CalibrationError(f"calibration: profiles missing: {', '.join(missing)}")
    if len(beams) != 4 or len(file_servos) != 4:
        raise CalibrationError("calibration: expected 4 beams and 4 servos")
    servos, timing = _servos_from_config(parse_config_h(config_h)) if config_h else (None, None)
    source = "config.h" if servos else "calibration file"
    return Calibration(profiles, noise, beams, gait, servos or file_servos, timing or file_timing, source)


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
    d.setdefault("servos", [{"min_us": s.min_us, "max_us": s.max_us, "trim_us": s.trim_us, "dir": s.dir}
                            for s in cal.servos])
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


# ---- motion model ------------------------------------------------------------------------------------

def wrap(theta):
    """Angle(s) into [-π, π)."""
    return (np.asarray(theta) + np.pi) % (2 * np.pi) - np.pi


# The heading change of one movement as the IMU's z gyro, integrated over the movement, would measure it: an
# assumed standard deviation, not a measured one. MPU-6050 at ±250 °/s: rate noise 0.005 °/s/√Hz (0.01° over a
# 4 s gait), a zero-rate offset left after an at-rest calibration of some 0.05 °/s (0.2° over 4 s), a scale error
# of about 1 % (0.17° of a 17° turn): together about 0.3° per movement, against 1.3° (forward) to 4.6° (step right)
# of the gait's own heading spread. The firmware sums the z rate over a MOVE (IMU's yaw_cdeg, Crawler.imu().turn);
# SimCrawler.measured_turn simulates that sum.
GYRO_TURN_SIGMA = math.radians(0.3)
GYRO_STREAM = 11  # the gyro's noise: random stream [seed, GYRO_STREAM], apart from the world's motion draws

BODY_RADIUS = 0.07  # metres: the body as a disc; the front and back sonars (x = +-0.07 m) sit on its edge
CONTACT_STEP = 0.002  # metres: a step's translation is checked this finely against walls (far below BODY_RADIUS)


def compose(pose, delta) -> np.ndarray:
    """Apply body-frame step(s) delta = (dx, dy, dθ) to world pose(s): translation, then rotation.

    x' = x + cos θ·dx − sin θ·dy,  y' = y + sin θ·dx + cos θ·dy,  θ' = wrap(θ + dθ); broadcasts over (N, 3).
    """
    pose = np.asarray(pose, dtype=float)
    delta = np.asarray(delta, dtype=float)
    x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]
    dx, dy, dth = delta[..., 0], delta[..., 1], delta[..., 2]
    c, s = np.cos(th), np.sin(th)
    return np.stack([x + c * dx - s * dy, y + s * dx + c * dy, wrap(th + dth)], axis=-1)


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


# ---- gait kinematics (docs/gait.md) -------------------------------------------------------------------

def servo_pct(us, servos=None) -> np.ndarray:
    """Pulse widths (..., 4) in µs to servo positions in % with the firmware's calibration."""
    servos = servos or default_calibration().servos
    us = np.asarray(us, dtype=float)
    return np.stack([servos[i].to_pct(us[..., i]) for i in range(4)], axis=-1)


def trace_array(servo_trace) -> np.ndarray:
    """A servo trace — frames (t_s, [us0, us1, us2, us3]) or an (N, 5) array — as an (N, 5) float array."""
    if isinstance(servo_trace, np.ndarray):
        arr = servo_trace.astype(float)
    else:
        arr = np.array([[float(t), *map(float, us)] for t, us in servo_trace], dtype=float).reshape(-1, 5)
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError("servo trace: expected frames (t_s, [us0, us1, us2, us3])")
    if len(arr) > 1 and np.any(np.diff(arr[:, 0]) < 0):
        raise ValueError("servo trace: time stamps must not decrease")
    return arr


def gait_displacement(servo_trace, calibration: Calibration | None = None) -> tuple[float, float, float]:
    """Body displacement (dx, dy, dθ) in the frame at the trace's start, from servo pulse frames.

    Between consecutive frames, the carrier is decided by the mean height of the two frames: below 50 % the big
    foot is planted, so its servo moving by Δp % moves the body by −Δp·big_stroke along x; otherwise the front
    and back feet are planted, and their tips moving by Δyf, Δyb (metres, +y left) move the body by
    ty = −(Δyf+Δyb)/2 and turn it by dθ = −(Δyf−Δyb)/(Lf+Lb). Feet in the air move nothing.
    """
    return compose_steps(gait_increments(servo_trace, calibration))


def compose_steps(steps) -> tuple[float, float, float]:
    """Body steps (K, 3), each in the body frame at its start, composed in order into one (dx, dy, dθ)."""
    pose = np.zeros(3)
    for step in steps:
        pose = compose(pose, step)
    return (float(pose[0]), float(pose[1]), float(pose[2]))


def gait_increments(servo_trace, calibration: Calibration | None = None) -> np.ndarray:
    """(K, 3) body steps (dx, dy, dθ) between consecutive frames, each in the body frame at its start; frames that
    move nothing are left out. Composed in order they are gait_displacement; the twin applies them one by one,
    so its true path does not depend on how the frames were batched."""
    cal = calibration or default_calibration()
    g = cal.gait
    arr = trace_array(servo_trace)
    if len(arr) < 2:
        return np.zeros((0, 3))
    p = servo_pct(arr[:, 1:], cal.servos)
    d = np.diff(p, axis=0)
    height = 0.5 * (p[1:, SERVO_HEIGHT] + p[:-1, SERVO_HEIGHT])
    on_big = height < CARRY_HEIGHT_PCT
    dyf = d[:, SERVO_FRONT] * g.front_stroke
    dyb = d[:, SERVO_BACK] * g.back_stroke
    inc = np.zeros((len(d), 3))
    inc[:, 0] = np.where(on_big, -d[:, SERVO_BIG] * g.big_stroke, 0.0)
    inc[:, 1] = np.where(on_big, 0.0, -(dyf + dyb) / 2)
    inc[:, 2] = np.where(on_big, 0.0, -(dyf - dyb) / (g.front_x + g.back_x))
    return inc[np.any(inc != 0.0, axis=1)]
