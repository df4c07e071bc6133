"""Beams as plain arrays: any count per scan, each with its own mounting pose, cone, range limits and noise."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# columns of a beam array (B, BEAM_COLS)
B_X, B_Y, B_ANGLE, B_TAN_HALF, B_MAX, B_MIN, B_SIGMA0, B_K, BEAM_COLS = range(9)

MAX_HALF_CONE = math.radians(80.0)  # the cone kernels need a convex wedge


def beam_array(beams: Sequence, noise=None) -> np.ndarray:
    """Pack beams (objects with x, y, angle, cone, max_range[, min_range]) into a (B, 8) float array.

    noise: one object with sigma0 and k (range sigma = sigma0 + k r, metres), a sequence of them (one per beam),
    or None when every beam carries its own sigma0 and k attributes.
    """
    beams = list(beams)
    if noise is None or hasattr(noise, "sigma0"):
        noises = [noise] * len(beams)
    else:
        noises = list(noise)
        if len(noises) != len(beams):
            raise ValueError(f"{len(noises)} noise models for {len(beams)} beams")
    out = np.zeros((len(beams), BEAM_COLS), dtype=np.float64)
    for i, (b, n) in enumerate(zip(beams, noises)):
        src = n if n is not None else b
        if not hasattr(src, "sigma0") or not hasattr(src, "k"):
            raise ValueError(f"beam {i}: no noise model (pass noise= or give the beam sigma0 and k)")
        half = 0.5 * float(b.cone)
        if not 0 <= half <= MAX_HALF_CONE:
            raise ValueError(f"beam {i}: cone {b.cone} rad outside [0, {2 * MAX_HALF_CONE:.3f}]")
        if not float(b.max_range) > 0:
            raise ValueError(f"beam {i}: max_range must be > 0")
        if float(src.sigma0) < 0 or float(src.k) < 0:
            raise ValueError(f"beam {i}: noise sigma0 and k must be >= 0")
        out[i] = (b.x, b.y, b.angle, math.tan(half), b.max_range, getattr(b, "min_range", 0.0), src.sigma0, src.k)
    return out


def range_array(ranges: Sequence, n_beams: int) -> np.ndarray:
    """Readings as floats in metres, NaN for no echo. Accepts floats, None, or SonarReading-like
    objects (their `value`, else their `mean`)."""
    vals = list(ranges)
    if len(vals) != n_beams:
        raise ValueError(f"{len(vals)} readings for {n_beams} beams")
    out = np.empty(n_beams, dtype=np.float64)
    for i, r in enumerate(vals):
        if r is not None and not isinstance(r, (int, float, np.floating, np.integer)):
            r = r.value if hasattr(r, "value") else getattr(r, "mean", r)  # a SonarReading: its estimate
        if r is None:
            out[i] = np.nan
            continue
        r = float(r)
        if math.isnan(r):
            out[i] = np.nan
        elif r < 0 or math.isinf(r):
            raise ValueError(f"reading {i}: range {r} must be finite and >= 0 (None for no echo)")
        else:
            out[i] = r
    return out
