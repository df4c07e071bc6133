"""FastSLAM over a CARMEN laser log (`crawler dataset run`): the same filter as the crawler's, with the laser's beams.

A scan is used when the odometry moved at least min_travel or turned at least min_turn since the last used one
(the first scan is always used); the odometry increment between used scans is the motion, a Gaussian in the body
frame whose spread grows with the step; each scan's beams are the laser's own (mounting, angles, range limits),
a reading at or beyond the usable range is a no echo (free space up to it, no obstacle). Outputs: the best
particle's map (map.png with the trajectory, map.pgm + map.yaml for ROS map_server), the trajectory
(trajectory.txt: `timestamp x y theta` per used scan, the best particle's path), and with relations Kümmerle's
metric (metrics.json).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .carmen import LaserScan, read_carmen, with_odometry
from .relations import read_relations, relative_pose, score_relations


@dataclass(frozen=True)
class LaserFilter:
    """The filter's settings for a laser log. Chosen on the first half of the Intel log (docs/slam.md).

    resolution: map cell (m); usable_range: readings at or beyond are no echo (m; the sensor's own maximum when
    smaller); min_range: readings below are not readings; cone: each beam's width (rad); sigma: range noise (m);
    min_travel (m), min_turn (rad): when a scan is used; odometry noise per step, standard deviations:
    translation a_tt |d| + a_tr |dθ| + floor_t, heading a_rt |d| + a_rr |dθ| + floor_r; the proposal."""

    resolution: float = 0.05
    usable_range: float = 20.0
    min_range: float = 0.05
    cone: float = math.radians(0.5)
    sigma: float = 0.02
    min_travel: float = 0.2
    min_turn: float = 0.25
    a_tt: float = 0.1
    a_tr: float = 0.05
    a_rt: float = 0.05
    a_rr: float = 0.1
    floor_t: float = 0.01
    floor_r: float = 0.01
    proposal: object = None  # slam.proposal.Proposal; None: its defaults
    model: object = None  # slam.SensorModel; None: SensorModel.laser()


@dataclass
class DatasetResult:
    particles: int
    scans_used: int
    times: np.ndarray
    trajectory: np.ndarray
    wall_s: float
    log_s: float
    score: object = None  # relations.RelationScore
    slam: object = None
    outputs: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The --json line's fields."""
        s = self.score.as_dict() if self.score is not None else {
            "relations_matched": 0, "trans_err_mean": None, "trans_err_std": None, "rot_err_mean_deg": None,
            "rot_err_std_deg": None}
        return {"particles": self.particles, "scans_used": self.scans_used, "trans_err_mean": s["trans_err_mean"],
                "trans_err_std": s["trans_err_std"], "rot_err_mean_deg": s["rot_err_mean_deg"],
                "rot_err_std_deg": s["rot_err_std_deg"], "relations_matched": s["relations_matched"],
                "wall_s": round(self.wall_s, 3), "log_s": round(self.log_s, 3),
                "realtime_factor": round(self.log_s / self.wall_s, 3) if self.wall_s > 0 else None}


def select_scans(scans: list[LaserScan], min_travel: float, min_turn: float) -> list[LaserScan]:
    """The first scan, then every scan whose odometry moved >= min_travel or turned >= min_turn since the last
    one kept."""
    out = []
    for s in scans:
        if not out:
            out.append(s)
            continue
        d = relative_pose(out[-1].odom, s.odom)
        if math.hypot(d[0], d[1]) >= min_travel or abs(d[2]) >= min_turn:
            out.append(s)
    return out


def beams_of(scan: LaserScan, cfg: LaserFilter):
    """The scan's beams in the robot's frame: the laser's mounting, its angles, the range limits."""
    mx, my, mth = scan.mount
    r_max = min(scan.max_range, cfg.usable_range)
    return [SimpleNamespace(x=mx, y=my, angle=mth + a, cone=cfg.cone, max_range=r_max, min_range=cfg.min_range,
                            sigma0=cfg.sigma, k=0.0) for a in scan.angles]


def odometry_step(a, b, cfg: LaserFilter):
    """(mean, cov) of the body-frame step from odometry pose a to b."""
    d = np.array(relative_pose(a, b))
    dist, turn = math.hypot(d[0], d[1]), abs(d[2])
    st = cfg.a_tt * dist + cfg.a_tr * turn + cfg.floor_t
    sr = cfg.a_rt * dist + cfg.a_rr * turn + cfg.floor_r
    return d, np.diag([st * st, st * st, sr * sr])


def run_log(log_path, particles: int = 30, seed: int = 0, relations=None, cfg: LaserFilter | None = None,
            out_dir=None, progress=None, scans=None, first: int | None = None,
            end_points: str = "tiles") -> DatasetResult:
    """The filter over the front laser of a CARMEN log. relations: a path or a list of relations.Relation.
    progress: a tqdm bar (isas_crawler.progress.progress_bar), advanced by one after every used scan.
    end_points: FastSLAM's (the mean end points' layout; "dense" for benchmarks).
    scans: the log's scans already read (a run of many seeds reads once); first: use only the first this many of
    the selected scans (parameters are chosen on the first half of a log)."""
    from ..slam import FastSLAM, GridSpec, Sensor, SensorModel
    from ..slam.beams import beam_array
    from ..slam.proposal import Proposal

    cfg = cfg or LaserFilter()
    t0 = time.perf_counter()
    if scans is None:
        log = read_carmen(log_path)
        scans = with_odometry(log)
    if not scans:
        raise ValueError(f"{log_path}: no laser scans with odometry")
    used = select_scans(scans, cfg.min_travel, cfg.min_turn)
    if first is not None:
        used = used[:first]
    rels = read_relations(relations) if isinstance(relations, (str, Path)) else relations
    beams = beams_of(used[0], cfg)
    model = cfg.model or SensorModel.laser()
    start = used[0].odom
    grid = GridSpec.around(start[0], start[1], size=8.0, res=cfg.resolution, grow=True)
    slam = FastSLAM(particles, sensor=Sensor(beams, model=model), grid=grid, start=start, seed=seed,
                    proposal=cfg.proposal or Proposal(), end_points=end_points)
    geometry = _geometry(used[0])
    packed = beam_array(beams)
    slam.update(used[0].ranges, packed)
    if progress is not None:
        progress.update(1)
    for k in range(1, len(used)):
        s = used[k]
        if _geometry(s) != geometry:  # the laser's geometry changed: this scan's own beams
            geometry = _geometry(s)
            packed = beam_array(beams_of(s, cfg))
        slam.step(odometry_step(used[k - 1].odom, s.odom, cfg), s.ranges, packed)
        if progress is not None:
            progress.set_postfix_str(f"neff {slam.neff:.2f}", refresh=False)
            progress.update(1)
    times = np.array([s.timestamp for s in used])
    traj = slam.best_path[1:]
    score = score_relations(times, traj, rels) if rels is not None else None
    result = DatasetResult(particles, len(used), times, traj, 0.0, float(times[-1] - times[0]), score, slam)
    if out_dir is not None:
        result.outputs = write_outputs(result, out_dir, Path(log_path).name if log_path else "log")
    result.wall_s = time.perf_counter() - t0
    return result


def _geometry(s: LaserScan):
    return (len(s.ranges), s.start_angle, s.resolution, s.max_range, s.mount)


def write_outputs(result: DatasetResult, out_dir, title: str) -> dict:
    """map.png, map.pgm + map.yaml, trajectory.txt and (with a score) metrics.json in out_dir."""
    from ..formats.rosmap import write_slam_map
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    slam = result.slam
    g = slam.grid
    ml = slam.best_map()
    paths = {}
    paths["yaml"], paths["pgm"] = write_slam_map(out, slam.best_log_odds(), g)
    paths["trajectory"] = out / "trajectory.txt"
    with open(paths["trajectory"], "w") as f:
        f.write("# timestamp x y theta (the best particle's path, one line per used scan)\n")
        for t, (x, y, th) in zip(result.times, result.trajectory):
            f.write(f"{t:.6f} {x:.4f} {y:.4f} {th:.5f}\n")
    paths["png"] = out / "map.png"
    save_map_png(paths["png"], ml, g, result.trajectory, f"{title}: {result.particles} particles")
    if result.score is not None:
        paths["metrics"] = out / "metrics.json"
        paths["metrics"].write_text(json.dumps({**result.summary(), "relations_total": result.score.total},
                                               indent=1) + "\n")
    return paths


def save_map_png(path, ml, g, trajectory, title, dpi=110):
    from matplotlib.figure import Figure
    from ..plots import EST_COLOUR, map_rgb
    occupied = np.argwhere(ml >= 0)
    if len(occupied):  # crop to what was seen, with a margin
        (i0, j0), (i1, j1) = occupied.min(0), occupied.max(0)
        i0, j0, i1, j1 = max(i0 - 10, 0), max(j0 - 10, 0), min(i1 + 11, ml.shape[0]), min(j1 + 11, ml.shape[1])
    else:
        i0, j0, i1, j1 = 0, 0, ml.shape[0], ml.shape[1]
    h, w = i1 - i0, j1 - j0
    fig = Figure(figsize=(max(4.0, 9.0 * w / max(h, w)) + 0.6, max(4.0, 9.0 * h / max(h, w))), dpi=dpi)
    ax = fig.add_subplot()
    ax.imshow(map_rgb(ml[i0:i1, j0:j1]), origin="lower", interpolation="nearest",
              extent=(g.x0 + j0 * g.res, g.x0 + j1 * g.res, g.y0 + i0 * g.res, g.y0 + i1 * g.res))
    ax.plot(trajectory[:, 0], trajectory[:, 1], "-", color=EST_COLOUR, linewidth=0.8, label="estimated path")
    ax.set_aspect("equal")
    ax.set_xlabel("x / m")
    ax.set_ylabel("y / m")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    return path


def config_dict(cfg: LaserFilter) -> dict:
    d = asdict(cfg)
    for k in ("proposal", "model"):
        d[k] = None if getattr(cfg, k) is None else asdict(getattr(cfg, k))
    return d
