"""Kümmerle et al.'s relations and their metric ("On measuring the accuracy of SLAM algorithms", Autonomous Robots
27(4), 2009): a relation says where the robot was at time t2 in the frame of its pose at time t1, as established
by hand-checked scan alignment. An estimated trajectory is scored on the relations whose two times it holds.

File format, one relation a line: `t1 t2 x y z roll pitch yaw` (seconds, metres, radians; a planar log has
z = roll = pitch = 0). `#` starts a comment.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .carmen import LineError, _is_float, _wrap, data_lines

MATCH_TOLERANCE_S = 0.1  # a relation's time matches a trajectory pose within this


class RelationError(LineError):
    """A line of a relations file that does not parse."""


@dataclass(frozen=True)
class Relation:
    t1: float
    t2: float
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class RelationScore:
    """The metric over the matched relations: translational error (m) and absolute rotational error (degrees),
    mean and population standard deviation; `errors` holds (t1, t2, translational m, rotational deg) of each."""

    matched: int
    total: int
    trans_mean: float
    trans_std: float
    rot_mean_deg: float
    rot_std_deg: float
    errors: tuple = ()

    def as_dict(self) -> dict:
        return {"relations_matched": self.matched, "trans_err_mean": self.trans_mean, "trans_err_std": self.trans_std,
                "rot_err_mean_deg": self.rot_mean_deg, "rot_err_std_deg": self.rot_std_deg}


def read_relations(path) -> list[Relation]:
    out = []
    for line_no, parts in data_lines(path):
        if len(parts) != 8:
            raise RelationError(path, line_no, f"expected 8 fields (t1 t2 x y z roll pitch yaw), got {len(parts)}")
        try:
            v = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise RelationError(path, line_no, f"expected numbers, got {bad!r}") from None
        if not all(math.isfinite(x) for x in v):
            raise RelationError(path, line_no, "expected finite numbers")
        out.append(Relation(v[0], v[1], v[2], v[3], v[7]))
    return out


def relative_pose(a, b):
    """Pose b in the frame of pose a (both (x, y, theta) in one frame)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return (c * dx + s * dy, -s * dx + c * dy, _wrap(b[2] - a[2]))


def match_times(times, t, tolerance=MATCH_TOLERANCE_S):
    """Index of the trajectory time nearest t, or None when none lies within tolerance. times: sorted."""
    k = int(np.searchsorted(times, t))
    best = None
    for j in (k - 1, k):
        if 0 <= j < len(times) and abs(times[j] - t) <= tolerance and (best is None or
                                                                          abs(times[j] - t) < abs(times[best] - t)):
            best = j
    return best


def score_relations(times, poses, relations, tolerance: float = MATCH_TOLERANCE_S) -> RelationScore:
    """Kümmerle's metric of the trajectory (times (T,), sorted; poses (T, 3)) on the relations both of whose times
    match a pose within `tolerance` seconds, at two different poses (a relation whose times fall on one and the
    same pose cannot be scored). For each: the estimated pose at t2 in the frame of the one at t1 against the
    relation; translational error = the norm of the difference of the translations (the norm of the translation
    of est ⊖ rel, the same), rotational error = |wrap(est θ - rel θ)|."""
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if len(times) != len(poses):
        raise ValueError(f"{len(times)} times for {len(poses)} poses")
    if len(times) > 1 and np.any(np.diff(times) < 0):
        raise ValueError("trajectory times must be sorted")
    errors = []
    for r in relations:
        i, j = match_times(times, r.t1, tolerance), match_times(times, r.t2, tolerance)
        if i is None or j is None or i == j:
            continue
        est = relative_pose(poses[i], poses[j])
        errors.append((r.t1, r.t2, math.hypot(est[0] - r.x, est[1] - r.y), math.degrees(abs(_wrap(est[2] - r.yaw)))))
    if not errors:
        return RelationScore(0, len(relations), math.nan, math.nan, math.nan, math.nan, ())
    e = np.array(errors)
    return RelationScore(len(errors), len(relations), float(e[:, 2].mean()), float(e[:, 2].std()),
                         float(e[:, 3].mean()), float(e[:, 3].std()), tuple(map(tuple, errors)))
