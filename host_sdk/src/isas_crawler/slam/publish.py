"""The published map: rebuilt after the run from the best particle's path and every recorded reading.

The particles localise on their own maps (sensor_model.SensorModel, tuned for position: the free space a long
reading carves is what makes a short reading unlikely), while the map a user gets is recomputed at the end, as
GMapping's slam_gmapping recomputes its published map from the best trajectory. Knowing the whole run, the
rebuild can be conservative in ways a filter on line cannot:

- it sees every reading before it decides, so a reading that passes a wall the run has found (from any pose,
  earlier or later) is taken for what it likely is, a multipath echo or a specular miss: it carves free space
  only up to that wall and marks nothing occupied (the filter's guard knows only the walls seen so far);
- occupied evidence comes only from readings that are the wall's direct echo, and the wall set is settled by a
  few rounds of that rule (a phantom band behind a real wall loses its readings, so it drops out);
- free space is carved only near the beam's axis (MapModel.carve_cone), where an echo at z says the strongest
  rays met nothing facing them, and only where the reading is probably the direct echo: its band holds a wall
  cell near the axis (then up to free_range) — a reading no wall explains (a multipath echo ending in unknown
  space, a ghost) carves only unexplained_range; a no-echo reading says nothing (a smooth wall at a slant
  mirrors the beam away). This is the half of MURIEL's idea (Konolige 1997: a sonar reading's evidence depends
  on whether the beam met the surface near face-on) that needs no wall directions: a specular miss at a slanted
  wall is unexplained, so it says nothing about the cells it passed.

The map is conservative: it leaves unknown what a reading cannot vouch for, so it knows fewer cells than the
particles' maps (experiment.py reports both, with the cells each knows).
Plain numpy over the run's readings (a few hundred): it runs once per run, not per particle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .beams import B_ANGLE, B_K, B_MAX, B_MIN, B_SIGMA0, B_TAN_HALF, B_X, B_Y
from .grid import FREE, OCCUPIED, UNKNOWN


@dataclass(frozen=True)
class MapModel:
    """The published map's inverse sensor model (log-odds in natural units; the ML map is its sign).

    l_occ: a direct echo's evidence for its band, spread over the arc (one cell of occ_width carries it all);
    wall_l: a cell is a wall when its occupied evidence reaches this (1.0: two face-on echoes, or many readings'
    arcs that agree); rounds: how many times the direct-echo rule and the wall set are settled against each
    other (from the second round on, an arc whose band holds wall cells gives its evidence to those cells: the
    echo came from one of them); wall_margin: a reading passes a wall when its band starts more than this beyond
    the nearest wall cell near its axis; l_free: per reading for each cell it carves; carve_cone: the opening
    (rad) around the axis within which free space is carved; free_range: a reading explained by a wall (its band
    holds a wall cell near the axis: the direct echo) carves no farther (m); unexplained_range: one that no wall
    explains (a multipath echo whose band lies in unknown space, a ghost) carves only this far; band_k, band_min:
    the band's half-width b = max(band_min, band_k sigma(z), res / 2).
    Chosen on the physical world's table, slanted and gap scenes, seeds 10-19 (docs/slam.md, "Physical world")."""

    l_occ: float = 0.85
    wall_l: float = 1.0
    rounds: int = 3
    wall_margin: float = 0.02
    l_free: float = -0.4
    carve_cone: float = math.radians(16.0)
    free_range: float = 1.0
    unexplained_range: float = 0.3
    band_k: float = 1.0
    band_min: float = 0.01
    occ_width: float = 0.03

    def __post_init__(self):
        if not (self.l_occ > 0 and self.l_free < 0):
            raise ValueError("l_occ must be > 0 and l_free < 0")
        if not 0 < self.carve_cone < math.pi or self.band_min <= 0 or self.occ_width <= 0:
            raise ValueError("carve_cone must lie in (0, pi), band_min and occ_width > 0")
        if self.free_range < 0 or self.unexplained_range < 0:
            raise ValueError("free_range and unexplained_range must be >= 0")
        if self.wall_l <= 0 or self.rounds < 1 or self.wall_margin < 0:
            raise ValueError("wall_l > 0, rounds >= 1, wall_margin >= 0")


class _Reading:
    """One echo's cells in its cone: flat indices, ranges, and which lie near the axis."""
    __slots__ = ("z", "b", "idx", "r", "axis")


def _readings(grid, path, scans, beams, model):
    h, w, res = grid.height, grid.width, grid.res
    xs = grid.x0 + (np.arange(w) + 0.5) * res
    ys = grid.y0 + (np.arange(h) + 0.5) * res
    tc = math.tan(0.5 * model.carve_cone)
    out = []
    for pose, z_row in zip(path, scans):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        for beam, z in zip(beams, z_row):
            if math.isnan(z) or z >= beam[B_MAX] or z < beam[B_MIN]:
                continue  # a no-echo reading says nothing here
            b = max(model.band_min, model.band_k * (beam[B_SIGMA0] + beam[B_K] * z), 0.5 * res)
            sx = pose[0] + c * beam[B_X] - s * beam[B_Y]
            sy = pose[1] + s * beam[B_X] + c * beam[B_Y]
            ang = pose[2] + beam[B_ANGLE]
            r_cap = z + b
            j0 = max(int((sx - r_cap - grid.x0) / res), 0)
            j1 = min(int((sx + r_cap - grid.x0) / res) + 1, w - 1)
            i0 = max(int((sy - r_cap - grid.y0) / res), 0)
            i1 = min(int((sy + r_cap - grid.y0) / res) + 1, h - 1)
            if j1 < j0 or i1 < i0:
                continue
            dx = (xs[j0:j1 + 1] - sx)[None, :]
            dy = (ys[i0:i1 + 1] - sy)[:, None]
            ca, sa = math.cos(ang), math.sin(ang)
            along = dx * ca + dy * sa
            across = np.abs(dy * ca - dx * sa)
            r = np.sqrt(dx * dx + dy * dy)
            inside = (along >= 0) & (across <= np.maximum(along * beam[B_TAN_HALF], 0.5 * res)) & (r <= r_cap)
            ii, jj = np.nonzero(inside)
            rd = _Reading()
            rd.z, rd.b = float(z), float(b)
            rd.idx = (ii + i0) * w + (jj + j0)
            rd.r = r[ii, jj]
            rd.axis = across[ii, jj] <= np.maximum(along[ii, jj] * tc, 0.5 * res)
            out.append((rd, 2.0 * z * beam[B_TAN_HALF]))
    return out


def rebuild_log_odds(grid, path, scans, beams, model: MapModel | None = None) -> np.ndarray:
    """The published map's log-odds (H, W) float grid from poses path[k] (x, y, theta in the map frame) and the
    readings scans[k] (one per beam, metres, NaN: no echo) of beam array `beams` (beams.beam_array)."""
    model = model or MapModel()
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) != len(scans):
        raise ValueError(f"path must be (K, 3) with one pose per scan, got {path.shape} for {len(scans)} scans")
    n_cells = grid.height * grid.width
    reads = _readings(grid, path, scans, beams, model)
    w_occ = max(model.occ_width, grid.res)
    walls = np.zeros(n_cells, dtype=bool)
    occ = np.zeros(n_cells)
    for k in range(model.rounds):
        occ = np.zeros(n_cells)
        for rd, arc in reads:
            if _nearest_wall(rd, walls) < rd.z - rd.b - model.wall_margin:
                continue  # passes a wall: a multipath echo or a miss, no evidence for its band
            band = np.abs(rd.r - rd.z) <= rd.b
            on = band & walls[rd.idx]
            if k > 0 and on.any():  # the echo came from the arc's cells the map holds for walls
                occ[rd.idx[on]] += model.l_occ * min(1.0, w_occ / (int(on.sum()) * grid.res))
            else:  # somewhere on the arc (Moravec-Elfes)
                occ[rd.idx[band]] += model.l_occ * min(1.0, w_occ / arc) if arc > 0 else model.l_occ
        new = occ >= model.wall_l
        if np.array_equal(new, walls):
            break
        walls = new
    walls = occ >= model.wall_l
    free = np.zeros(n_cells)
    for rd, _ in reads:
        wall_r = _nearest_wall(rd, walls)
        if wall_r < rd.z - rd.b:  # passes a wall: free space only up to it
            stop = wall_r - rd.b
        elif (walls[rd.idx] & rd.axis & (np.abs(rd.r - rd.z) <= rd.b)).any():  # the direct echo of a wall
            stop = min(rd.z - rd.b, model.free_range)
        else:  # no wall explains it
            stop = min(rd.z - rd.b, model.unexplained_range)
        free[rd.idx[rd.axis & (rd.r < stop)]] += model.l_free
    lo = np.where(walls, np.maximum(occ + free, 1e-3), free)  # a settled wall stays a wall
    return lo.reshape(grid.height, grid.width)


def _nearest_wall(rd, walls):
    hit = walls[rd.idx] & rd.axis
    return float(rd.r[hit].min()) if hit.any() else math.inf


def rebuild_map(grid, path, scans, beams, model: MapModel | None = None) -> np.ndarray:
    """The published map as the ML map: -1 unknown, 0 free, 1 occupied (rows = y, cols = x)."""
    lo = rebuild_log_odds(grid, path, scans, beams, model)
    out = np.full(lo.shape, UNKNOWN, dtype=np.int8)
    out[lo < 0] = FREE
    out[lo > 0] = OCCUPIED
    return out


__all__ = ["MapModel", "rebuild_log_odds", "rebuild_map"]
