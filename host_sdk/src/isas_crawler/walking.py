"""Walking errors of a three-legged walker: how the true step differs from the gait kinematics' nominal step.

The world's motion (physics.Physics), used by SimCrawler and the twin's world. The filter's motion model is the
calibration's Gaussian per profile (models.MotionProfile); the world is not (docs/slam.md, "Physical world"):

  bias    a systematic error of the robot on its surface: translation scale, turn scale, heading drift and
          sideways drift per metre walked (servo trim, foot friction, the surface's give). It belongs to the
          robot and the surface, not to a run: drawn from `surface_seed` (a scene's "surface_seed", else one
          derived from the scene's name), so `crawler calibrate gait` in the same world measures it. On top of it
          each run has a small scale of its own (the battery's charge), drawn from the run's seed.
  tails   heavy-tailed per-step noise: Student-t (ν = 3) with the profile's spread, not a Gaussian. Legged
          robots' odometry errors are heavy-tailed (foot placement, a leg catching: e.g. Bloesch et al.,
          "State estimation for legged robots", RSS 2012, and the report's crawler, whose steps scattered
          far beyond the profile's σ now and then).
  slips   occasionally a foot slips: the step loses part of its translation and the body yaws by a kick.

Walls still stop the body (sim.move_with_contact): these errors shape the commanded step before contact.
"""
from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass

import numpy as np

EFFECTS = ("bias", "tails", "slips")


@dataclass(frozen=True)
class WalkingErrors:
    bias: bool = True
    tails: bool = True
    slips: bool = True
    scale_sigma: float = 0.05  # systematic translation scale, 1 + N(0, 5 %)
    turn_scale_sigma: float = 0.06  # systematic turn scale
    yaw_drift_sigma: float = math.radians(12.0)  # systematic heading drift, rad per metre walked (0.36° a 3 cm step)
    side_drift_sigma: float = 0.03  # systematic sideways drift, m per metre walked
    battery_sigma: float = 0.01  # the run's own translation scale on top of the systematic one
    tail_dof: float = 3.0
    tail_scale: float = 0.7  # the t noise's scale against the profile's σ (variance 0.7² · 3 = 1.5× the profile's)
    p_slip: float = 0.03  # per movement
    slip_keep: tuple = (0.3, 0.8)  # share of the translation a slipping step keeps
    slip_yaw: float = math.radians(3.0)  # σ of a slip's heading kick

    def without(self, *effects) -> "WalkingErrors":
        bad = [e for e in effects if e not in EFFECTS]
        if bad:
            raise ValueError(f"unknown walking effect(s) {', '.join(bad)}; known: {', '.join(EFFECTS)}")
        return dataclasses.replace(self, **{e: False for e in effects})


def surface_seed(scene) -> int:
    """The seed of a scene's systematic gait error: its "surface_seed", else a hash of its name."""
    extra = getattr(scene, "extra", {}) or {}
    v = extra.get("surface_seed")
    if isinstance(v, int) and not isinstance(v, bool):
        return v
    return zlib.crc32(str(getattr(scene, "name", "scene")).encode())


@dataclass(frozen=True)
class GaitBias:
    """One robot-on-a-surface's systematic error (and this run's battery scale)."""
    scale: float = 1.0
    turn_scale: float = 1.0
    yaw_per_m: float = 0.0
    side_per_m: float = 0.0

    @classmethod
    def draw(cls, errors: WalkingErrors, surface: int, run_seed=None) -> "GaitBias":
        if not errors.bias:
            return cls()
        g = np.random.default_rng([int(surface) & 0xFFFFFFFF, 0xB1A5])
        z = g.standard_normal(4)
        battery = np.random.default_rng([int(run_seed), 0xBA77]).standard_normal() if isinstance(
            run_seed, (int, np.integer)) else 0.0
        return cls(1.0 + errors.scale_sigma * z[0] + errors.battery_sigma * battery,
                   1.0 + errors.turn_scale_sigma * z[1], errors.yaw_drift_sigma * z[2],
                   errors.side_drift_sigma * z[3])

    def apply(self, step) -> np.ndarray:
        """The biased body-frame step (dx, dy, dθ) for a nominal one (linear: frames or whole movements alike)."""
        dx, dy, dth = (float(v) for v in step)
        dist = math.hypot(dx, dy)
        return np.array([self.scale * dx, self.scale * dy + self.side_per_m * dist,
                         self.turn_scale * dth + self.yaw_per_m * dist])


class Walker:
    """Turns nominal steps into true ones: the bias, then heavy-tailed noise and slips from `rng`."""

    def __init__(self, errors: WalkingErrors, bias: GaitBias, rng):
        self.errors = errors
        self.bias = bias
        self.rng = rng
        self.slips = 0

    def movement(self, nominal, cov_sqrt) -> np.ndarray:
        """One whole movement: nominal step → true step, with noise shaped by the profile's covariance."""
        e = self.errors
        step = self.bias.apply(nominal)
        if e.tails:
            t = self.rng.standard_t(e.tail_dof, 3) * e.tail_scale
        else:
            t = self.rng.standard_normal(3)
        step = step + np.asarray(cov_sqrt) @ t
        if e.slips and self.rng.random() < e.p_slip:
            keep = self.rng.uniform(*e.slip_keep)
            step[:2] *= keep
            step[2] += e.slip_yaw * self.rng.standard_normal()
            self.slips += 1
        return step


__all__ = ["WalkingErrors", "GaitBias", "Walker", "surface_seed", "EFFECTS"]
