"""Slow, obvious numpy/Python versions of every kernel in kernels.py, for the tests and the benchmark ratio.

Each cone is evaluated as a boolean mask over the whole grid; no row intervals, no numba.
"""
from __future__ import annotations

import math

import numpy as np

from .beams import B_ANGLE, B_K, B_MAX, B_SIGMA0, B_TAN_HALF, B_X, B_Y
from .sensor_model import (MODE_HEURISTIC, MODE_SONAR, P_BAND_K, P_BAND_MIN, P_CAP_K, P_CELL_VAR, P_FREE_RANGE,
                           P_LAMBDA_SHORT, P_NOECHO_FREE_RANGE, P_P_NOECHO_CLEAR, P_P_NOECHO_OBSTACLE, P_Q_FREE,
                           P_OCC_WIDTH, P_Q_CONFIRMED, P_Q_MAX, P_Q_OCC, P_TEMPER, P_W_HIT, P_W_NEW, P_W_RAND,
                           P_W_SHORT, P_W_TENTATIVE)


def wrap_angle(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def propagate(poses, eps, mean, chol):
    d = mean[None, :] + eps @ chol.T
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    poses[:, 0] += c * d[:, 0] - s * d[:, 1]
    poses[:, 1] += s * d[:, 0] + c * d[:, 1]
    poses[:, 2] = wrap_angle(poses[:, 2] + d[:, 2])


def cone_geometry(shape, pose, beam, x0, y0, res):
    """Offsets (dx, dy) of every cell centre from the sensor, its direction cosines, and the ranges."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    sx = pose[0] + c * beam[B_X] - s * beam[B_Y]
    sy = pose[1] + s * beam[B_X] + c * beam[B_Y]
    ang = pose[2] + beam[B_ANGLE]
    dx = (x0 + (np.arange(shape[1]) + 0.5) * res - sx)[None, :]
    dy = (y0 + (np.arange(shape[0]) + 0.5) * res - sy)[:, None]
    ca, sa = math.cos(ang), math.sin(ang)
    along = dx * ca + dy * sa
    across = dy * ca - dx * sa
    r2 = dx * dx + dy * dy
    return along, across, r2


def cone_mask(shape, pose, beam, r_cap, x0, y0, res):
    along, across, r2 = cone_geometry(shape, pose, beam, x0, y0, res)
    inside = np.abs(across) <= np.maximum(along * beam[B_TAN_HALF], 0.5 * res)
    return (along >= 0.0) & inside & (r2 <= r_cap * r_cap), r2


def band_half_width(z, beam, params):
    return max(params[P_BAND_MIN], params[P_BAND_K] * (beam[B_SIGMA0] + beam[B_K] * z))


def beam_log_likelihood(grid, pose, beam, z, params, x0, y0, res):
    """log p(z | map, pose) of one beam (sensor_model.SensorModel)."""
    r_max = beam[B_MAX]
    no_echo = math.isnan(z) or z >= r_max
    if no_echo:
        mask, _ = cone_mask(grid.shape, pose, beam, r_max, x0, y0, res)
        p = params[P_P_NOECHO_OBSTACLE] if (mask & (grid > 0)).any() else params[P_P_NOECHO_CLEAR]
        return params[P_TEMPER] * math.log(p)
    sigma = beam[B_SIGMA0] + beam[B_K] * z
    sigma_e = math.sqrt(sigma * sigma + params[P_CELL_VAR] * res * res)
    b = band_half_width(z, beam, params)
    mask, r2 = cone_mask(grid.shape, pose, beam, min(r_max, z + params[P_CAP_K] * sigma_e), x0, y0, res)
    occ = mask & (grid > 0)
    z_min = math.sqrt(r2[occ].min()) if occ.any() else math.inf
    sure = mask & (grid >= params[P_Q_CONFIRMED])
    z_sure = math.sqrt(r2[sure].min()) if sure.any() else math.inf
    band = mask & (r2 >= max(z - b, 0.0) ** 2) & (r2 <= (z + b) ** 2)
    n_band = int(band.sum())
    n_known = int((band & (grid != 0)).sum())
    p = range_likelihood(z, z_min, n_band, n_known, sigma_e, b, r_max, params)
    if z_sure > z_min:  # the nearest occupied cell is tentative: or the echo came from the nearest confirmed one
        w_t = params[P_W_TENTATIVE]
        p = w_t * p + (1.0 - w_t) * range_likelihood(z, z_sure, n_band, n_known, sigma_e, b, r_max, params)
    return params[P_TEMPER] * math.log(p)


def range_likelihood(z, z_min, n_band, n_known, sigma_e, b, r_max, params):
    """p(z | z*): hit around z*, unexplored band, short return, random reading."""
    p = params[P_W_RAND] / r_max
    if z_min < math.inf:
        p += params[P_W_HIT] * math.exp(-0.5 * ((z - z_min) / sigma_e) ** 2) / (math.sqrt(2 * math.pi) * sigma_e)
    if z < z_min - b:
        p += params[P_W_NEW] * (1.0 if n_band == 0 else (n_band - n_known) / n_band) / (math.sqrt(2 * math.pi) *
                                                                                        sigma_e)
    if z < z_min:
        lam = params[P_LAMBDA_SHORT]
        p += params[P_W_SHORT] * lam * math.exp(-lam * z) / (1.0 - math.exp(-lam * z_min))
    return p


def beam_map_update(grid, pose, beam, z, params, x0, y0, res, prob):
    """Inverse sonar model over the cone, in place; returns (sum of squared changes of p(m_i), cells changed)."""
    r_max = beam[B_MAX]
    no_echo = math.isnan(z) or z >= r_max
    if no_echo:
        b, r_free = 0.0, min(params[P_NOECHO_FREE_RANGE], r_max)
        r_cap = r_free
    else:
        b = band_half_width(z, beam, params)
        r_free, r_cap = min(z - b, params[P_FREE_RANGE]), z + b
    if r_cap <= 0.0:
        return 0.0, 0
    mask, r2 = cone_mask(grid.shape, pose, beam, r_cap, x0, y0, res)
    free = mask & (r2 < r_free ** 2) if r_free > 0 else np.zeros_like(mask)
    if no_echo:
        occ = np.zeros_like(mask)
        q_occ = 0
    else:
        occ = mask & ~free & (r2 >= max(z - b, 0.0) ** 2) & (r2 <= (z + b) ** 2)
        arc, w = 2.0 * z * beam[B_TAN_HALF], max(params[P_OCC_WIDTH], res)
        q_occ = int(params[P_Q_OCC]) if arc <= w else max(1, int(round(params[P_Q_OCC] * w / arc)))
    inc = np.where(free, int(params[P_Q_FREE]), 0) + np.where(occ, q_occ, 0)
    old = grid.astype(np.int64)
    q_max = int(params[P_Q_MAX])
    new = np.clip(old + inc, -q_max, q_max)
    touched = free | occ
    grid[:] = new.astype(np.int8)
    d = prob[new[touched] + 128] - prob[old[touched] + 128]
    return float(np.sum(d * d)), int(touched.sum())


def scan_update(maps, poses, beams, ranges, params, x0, y0, res, mode, prob, loglik):
    """Every particle, beam by beam: the likelihood on the map as the earlier beams left it, then the update."""
    for p in range(maps.shape[0]):
        ll, sq, n = 0.0, 0.0, 0
        for k in range(beams.shape[0]):
            if mode == MODE_SONAR:
                ll += beam_log_likelihood(maps[p], poses[p], beams[k], ranges[k], params, x0, y0, res)
            s, c = beam_map_update(maps[p], poses[p], beams[k], ranges[k], params, x0, y0, res, prob)
            sq, n = sq + s, n + c
        if mode == MODE_HEURISTIC:
            ll = -math.log(1.0 + (sq / n if n else 0.0))
        loglik[p] = ll


def normalise_log_weights(logw):
    w = np.exp(logw - np.max(logw))
    return w / w.sum()


def effective_sample_size(w):
    return 1.0 / (len(w) * float(np.sum(np.asarray(w) ** 2)))


def systematic_resample(w, u0):
    n = len(w)
    pointers = (u0 + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(w), pointers, side="left"), n - 1)


def plan_copies(idx):
    n = len(idx)
    counts = np.bincount(idx, minlength=n)
    free = [k for k in range(n) if counts[k] == 0]
    extra = [k for k in range(n) for _ in range(counts[k] - 1)]
    parent = np.arange(n)
    parent[free] = extra
    return parent, np.array(extra, dtype=np.int64), np.array(free, dtype=np.int64)


def copy_maps(maps, src, dst):
    for s, d in zip(src, dst):
        maps[d] = maps[s].copy()


def body_clearance(grid, cx, cy, radius, q_block, x0, y0, res):
    """Distance from (cx, cy) to the nearest cell centre with q >= q_block, at most radius."""
    rows, cols = np.nonzero(grid >= q_block)
    if len(rows) == 0:
        return radius
    dx = x0 + (cols + 0.5) * res - cx
    dy = y0 + (rows + 0.5) * res - cy
    return math.sqrt(min(radius * radius, float(np.min(dx * dx + dy * dy))))


def stop_at_walls(maps, before, poses, radius, q_block, step, x0, y0, res):
    """kernels.stop_at_walls on plain (N, H, W) grids: every piece of every step checked against the whole grid."""
    stopped = 0
    for p in range(poses.shape[0]):
        bx, by, ex, ey = before[p, 0], before[p, 1], poses[p, 0], poses[p, 1]
        k = max(1, int(math.ceil(math.hypot(ex - bx, ey - by) / step)))
        prev = body_clearance(maps[p], bx, by, radius, q_block, x0, y0, res)
        for s in range(1, k + 1):
            f = s / k
            gap = body_clearance(maps[p], bx + f * (ex - bx), by + f * (ey - by), radius, q_block, x0, y0, res)
            if gap < radius and gap < prev:
                g = (s - 1) / k
                poses[p, 0], poses[p, 1] = bx + g * (ex - bx), by + g * (ey - by)
                stopped += 1
                break
            prev = gap
    return stopped
