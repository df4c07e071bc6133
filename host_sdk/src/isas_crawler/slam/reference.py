"""Slow, obvious numpy/Python versions of every kernel in kernels.py, for the tests and the benchmark ratio.

Each cone is evaluated as a boolean mask over the whole grid; no row intervals, no numba. Maps are plain (N, H, W)
int8 grids (not tiled); grid and model are the same records the kernels take (grid.GridGeometry,
sensor_model.ModelArrays), so each function here has its kernel's signature.
"""
from __future__ import annotations

import math

import numpy as np

from .beams import B_ANGLE, B_K, B_MAX, B_MIN, B_SIGMA0, B_TAN_HALF, B_X, B_Y
from .sensor_model import (MODE_HEURISTIC, MODE_SONAR, P_BAND_K, P_BAND_MIN, P_CAP_K, P_CARVE_TAN, P_CELL_VAR,
                           P_CLEAR_RANGE, P_FREE_RANGE, P_LAMBDA_SHORT, P_NOECHO_FREE_RANGE, P_P_NOECHO_CLEAR,
                           P_P_NOECHO_OBSTACLE, P_Q_FREE, P_OCC_WIDTH, P_Q_CONFIRMED, P_Q_MAX, P_Q_OCC, P_TEMPER,
                           P_W_HIT, P_W_NEW, P_W_OBLIQUE, P_W_RAND, P_W_SHORT, P_W_TENTATIVE, P_Q_GUARD,
                           P_W_LONG, P_FACE_COS2, P_W_FACE, FACE_LINE, FACE_MIN_CELLS, FACE_WINDOW)


def wrap_angle(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def propagate(poses, eps, mean, chol):
    propagate_each(poses, eps, np.broadcast_to(mean, poses.shape), chol)


def propagate_each(poses, eps, means, chol):
    d = means + eps @ chol.T
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    poses[:, 0] += c * d[:, 0] - s * d[:, 1]
    poses[:, 1] += s * d[:, 0] + c * d[:, 1]
    poses[:, 2] = wrap_angle(poses[:, 2] + d[:, 2])


def cone_geometry(grid, pose, beam):
    """Offsets (dx, dy) of every cell centre from the sensor, its direction cosines, and the ranges."""
    x0, y0, res = grid.x0, grid.y0, grid.res
    c, s = math.cos(pose[2]), math.sin(pose[2])
    sx = pose[0] + c * beam[B_X] - s * beam[B_Y]
    sy = pose[1] + s * beam[B_X] + c * beam[B_Y]
    ang = pose[2] + beam[B_ANGLE]
    dx = (x0 + (np.arange(grid.width) + 0.5) * res - sx)[None, :]
    dy = (y0 + (np.arange(grid.height) + 0.5) * res - sy)[:, None]
    ca, sa = math.cos(ang), math.sin(ang)
    along = dx * ca + dy * sa
    across = dy * ca - dx * sa
    r2 = dx * dx + dy * dy
    return along, across, r2


def cone_mask(grid, pose, beam, r_cap):
    along, across, r2 = cone_geometry(grid, pose, beam)
    inside = np.abs(across) <= np.maximum(along * beam[B_TAN_HALF], 0.5 * grid.res)
    return (along >= 0.0) & inside & (r2 <= r_cap * r_cap), r2


def band_half_width(z, beam, params, res):
    """Half-width of the echo's band: band_min, band_k sigma(z), and at least half a cell, so a narrow beam marks
    a cell wherever its reading falls between two cell centres (at 2 cm cells band_min already is half a cell)."""
    return max(params[P_BAND_MIN], params[P_BAND_K] * (beam[B_SIGMA0] + beam[B_K] * z), 0.5 * res)


def beam_log_likelihood(q, grid, pose, beam, z, model):
    """log p(z | map, pose) of one beam (sensor_model.SensorModel) on the (H, W) map q."""
    params, res = model.params, grid.res
    if z < beam[B_MIN]:  # below the beam's minimum range: not a reading (NaN compares false: no echo goes on)
        return 0.0
    r_max = beam[B_MAX]
    no_echo = math.isnan(z) or z >= r_max
    if no_echo:
        mask, _ = cone_mask(grid, pose, beam, r_max)
        p = params[P_P_NOECHO_OBSTACLE] if (mask & (q > 0)).any() else params[P_P_NOECHO_CLEAR]
        return params[P_TEMPER] * math.log(p)
    sigma = beam[B_SIGMA0] + beam[B_K] * z
    sigma_e = math.sqrt(sigma * sigma + params[P_CELL_VAR] * res * res)
    b = band_half_width(z, beam, params, res)
    mask, r2 = cone_mask(grid, pose, beam, min(r_max, z + params[P_CAP_K] * sigma_e))
    along, across, _ = cone_geometry(grid, pose, beam)
    u = np.minimum(1.0, np.abs(across) / np.maximum(along * beam[B_TAN_HALF], 1e-12))  # kernels.off_axis
    occ = mask & (q > 0)
    z_min, u_min = _nearest(r2, u, occ)
    sure = mask & (q >= params[P_Q_CONFIRMED])
    z_sure, u_sure = _nearest(r2, u, sure)
    band = mask & (r2 >= max(z - b, 0.0) ** 2) & (r2 <= (z + b) ** 2)
    n_band = int(band.sum())
    n_known = int((band & (q != 0)).sum())
    p = range_likelihood(z, z_min, n_band, n_known, sigma_e, b, r_max, params, u_min)
    if z_sure > z_min:  # the nearest occupied cell is tentative: or the echo came from the nearest confirmed one
        w_t = params[P_W_TENTATIVE]
        p = w_t * p + (1.0 - w_t) * range_likelihood(z, z_sure, n_band, n_known, sigma_e, b, r_max, params, u_sure)
    w_f = params[P_W_FACE]
    if w_f > 0.0:  # or from the nearest wall that faces the beam (SensorModel.face_angle)
        z_face = cone_nearest_facing(q, grid, pose, beam, min(r_max, z + params[P_CAP_K] * sigma_e),
                                     params[P_Q_CONFIRMED], params[P_FACE_COS2])
        p = (1.0 - w_f) * p + w_f * range_likelihood(z, z_face, n_band, n_known, sigma_e, b, r_max, params, 0.0)
    return params[P_TEMPER] * math.log(p)


def _nearest(r2, u, cells):
    """(range, off-axis share) of the nearest of `cells`; among equally near ones the one nearest the axis."""
    if not cells.any():
        return math.inf, 1.0
    r2c, uc = r2[cells], u[cells]
    m = r2c.min()
    return math.sqrt(m), float(uc[r2c == m].min())


def range_likelihood(z, z_min, n_band, n_known, sigma_e, b, r_max, params, u_min=1.0):
    """p(z | z*): hit around z*, unexplored band, short return, random reading; u_min: z*'s cell's off-axis share
    (SensorModel.w_oblique)."""
    p = params[P_W_RAND] / r_max
    g = 1.0 - params[P_W_OBLIQUE] * u_min * u_min
    if z_min < math.inf:
        p += g * params[P_W_HIT] * math.exp(-0.5 * ((z - z_min) / sigma_e) ** 2) / (math.sqrt(2 * math.pi) * sigma_e)
    if z < z_min - b:
        p += params[P_W_NEW] * (1.0 if n_band == 0 else (n_band - n_known) / n_band) / (math.sqrt(2 * math.pi) *
                                                                                        sigma_e)
    if z < z_min:
        lam = params[P_LAMBDA_SHORT]
        p += params[P_W_SHORT] * lam * math.exp(-lam * z) / (1.0 - math.exp(-lam * z_min))
    elif z > z_min + b:  # a long echo (SensorModel.w_long), and the direct echo z*'s wall did not send (w_oblique)
        p += (params[P_W_LONG] + (1.0 - g) * params[P_W_HIT]) / max(r_max - z_min, b)
    return p


def faces(q, i, j, dx, dy, q_min, cos2):
    """Whether the wall through cell (i, j) of the (H, W) map q, (dx, dy) from the sensor, faces the beam: the
    principal axis of the cells with q >= q_min in the FACE_WINDOW around it, by its doubled angle (kernels.faces)."""
    w = FACE_WINDOW
    i0, i1, j0, j1 = max(i - w, 0), min(i + w, q.shape[0] - 1), max(j - w, 0), min(j + w, q.shape[1] - 1)
    di, dj = np.nonzero(q[i0:i1 + 1, j0:j1 + 1] >= q_min)
    di, dj = di + (i0 - i), dj + (j0 - j)
    n = len(di)
    if n < FACE_MIN_CELLS:
        return True
    a = float(n * int((dj * dj).sum()) - int(dj.sum()) ** 2)
    c = float(n * int((di * di).sum()) - int(di.sum()) ** 2)
    b = float(n * int((di * dj).sum()) - int(di.sum()) * int(dj.sum()))
    ell = math.sqrt((a - c) * (a - c) + 4.0 * b * b)
    if a + c <= 0.0 or ell < FACE_LINE * (a + c):
        return True
    return -((a - c) * (dx * dx - dy * dy) + 4.0 * b * dx * dy) >= cos2 * ell * (dx * dx + dy * dy)


def cone_nearest_facing(q, grid, pose, beam, r_cap, q_min, cos2):
    """Distance to the nearest cell with q >= q_min in the cone up to r_cap whose wall faces the beam (faces)."""
    mask, r2 = cone_mask(grid, pose, beam, r_cap)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    sx = pose[0] + c * beam[B_X] - s * beam[B_Y]
    sy = pose[1] + s * beam[B_X] + c * beam[B_Y]
    ii, jj = np.nonzero(mask & (q >= q_min))
    for k in np.argsort(r2[ii, jj], kind="stable"):
        i, j = int(ii[k]), int(jj[k])
        dx = grid.x0 + (j + 0.5) * grid.res - sx
        dy = grid.y0 + (i + 0.5) * grid.res - sy
        if faces(q, i, j, dx, dy, q_min, cos2):
            return math.sqrt(r2[i, j])
    return math.inf


def cone_nearest_sure(q, grid, pose, beam, r_cap, q_min):
    """Distance to the nearest cell with q >= q_min in the cone up to r_cap (inf: none)."""
    mask, r2 = cone_mask(grid, pose, beam, r_cap)
    sure = mask & (q >= q_min)
    return math.sqrt(r2[sure].min()) if sure.any() else math.inf


def beam_map_update(q, grid, pose, beam, z, model):
    """Inverse sonar model over the cone, in place on the (H, W) map q; returns (sum of squared changes of p(m_i),
    cells changed)."""
    params, prob, res = model.params, model.prob, grid.res
    if z < beam[B_MIN]:
        return 0.0, 0
    r_max = beam[B_MAX]
    no_echo = math.isnan(z) or z >= r_max
    if no_echo:
        b, r_free = 0.0, min(params[P_NOECHO_FREE_RANGE], r_max)
        r_cap = r_free
    else:
        b = band_half_width(z, beam, params, res)
        r_free, r_cap = min(z - b, params[P_FREE_RANGE]), z + b
    r_clear = r_free if no_echo else min(z - b, params[P_CLEAR_RANGE])  # SensorModel.clear_range
    guarded = False
    if not no_echo and int(params[P_Q_GUARD]) > 0 and z - b > 0.0:  # SensorModel.l_guard
        z_guard = cone_nearest_sure(q, grid, pose, beam, z - b, int(params[P_Q_GUARD]))
        if z_guard < z - b:
            r_free, guarded = min(r_free, z_guard - b), True
            r_clear = min(r_clear, z_guard - b)
    if r_cap <= 0.0:
        return 0.0, 0
    mask, r2 = cone_mask(grid, pose, beam, r_cap)
    free = mask & (r2 < r_free ** 2) if r_free > 0 else np.zeros_like(mask)
    tc = params[P_CARVE_TAN]
    clear = mask & ~free & (r2 < r_clear ** 2) & (q > 0) if r_clear > max(r_free, 0.0) else np.zeros_like(mask)
    if 0.0 < tc < beam[B_TAN_HALF]:  # SensorModel.carve_cone: free space only near the axis
        along, across, _ = cone_geometry(grid, pose, beam)
        near_axis = np.abs(across) <= np.maximum(along * tc, 0.5 * res)
        free &= near_axis
        clear &= near_axis
    if no_echo:
        occ = np.zeros_like(mask)
        q_occ = 0
    else:
        occ = mask & ~free & (r2 >= max(z - b, 0.0) ** 2) & (r2 <= (z + b) ** 2)
        arc, w = 2.0 * z * beam[B_TAN_HALF], max(params[P_OCC_WIDTH], res)
        q_occ = int(params[P_Q_OCC]) if arc <= w else max(1, int(round(params[P_Q_OCC] * w / arc)))
        q_occ = 0 if guarded else q_occ
    inc = np.where(free | clear, int(params[P_Q_FREE]), 0) + np.where(occ, q_occ, 0)
    old = q.astype(np.int64)
    q_max = int(params[P_Q_MAX])
    new = np.clip(old + inc, -q_max, q_max)
    new = np.where(clear, np.maximum(new, 0), new)  # past free_range: occupied evidence off, never free
    touched = free | occ | clear
    q[:] = new.astype(np.int8)
    d = prob[new[touched] + 128] - prob[old[touched] + 128]
    return float(np.sum(d * d)), int(touched.sum())


def scan_update(maps, grid, poses, beams, ranges, model, loglik):
    """Every particle, beam by beam: the likelihood on the map as the earlier beams left it, then the update."""
    for p in range(maps.shape[0]):
        ll, sq, n = 0.0, 0.0, 0
        for k in range(beams.shape[0]):
            if model.mode == MODE_SONAR:
                ll += beam_log_likelihood(maps[p], grid, poses[p], beams[k], ranges[k], model)
            s, c = beam_map_update(maps[p], grid, poses[p], beams[k], ranges[k], model)
            sq, n = sq + s, n + c
        if model.mode == MODE_HEURISTIC:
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


def body_clearance(q, grid, cx, cy, radius, q_block):
    """Distance from (cx, cy) to the nearest cell centre with q >= q_block, at most radius."""
    x0, y0, res = grid.x0, grid.y0, grid.res
    rows, cols = np.nonzero(q >= q_block)
    if len(rows) == 0:
        return radius
    dx = x0 + (cols + 0.5) * res - cx
    dy = y0 + (rows + 0.5) * res - cy
    return math.sqrt(min(radius * radius, float(np.min(dx * dx + dy * dy))))


def stop_at_walls(maps, grid, before, poses, radius, q_block, step):
    """kernels.stop_at_walls on plain (N, H, W) grids: every piece of every step checked against the whole grid."""
    stopped = 0
    for p in range(poses.shape[0]):
        bx, by, ex, ey = before[p, 0], before[p, 1], poses[p, 0], poses[p, 1]
        k = max(1, int(math.ceil(math.hypot(ex - bx, ey - by) / step)))
        prev = body_clearance(maps[p], grid, bx, by, radius, q_block)
        for s in range(1, k + 1):
            f = s / k
            gap = body_clearance(maps[p], grid, bx + f * (ex - bx), by + f * (ey - by), radius, q_block)
            if gap < radius and gap < prev:
                g = (s - 1) / k
                poses[p, 0], poses[p, 1] = bx + g * (ex - bx), by + g * (ey - by)
                stopped += 1
                break
            prev = gap
    return stopped


# -- the scan-matching proposal (proposal.py) ------------------------------------------------------------------

def field_log_likelihood(q, grid, x, y, th, ends, settings):
    """proposal.field_log_likelihood on an (H, W) map: every end point's window as a numpy slice of the grid."""
    from .proposal import S_Q_OCC, S_SIGMA, S_TEMPER, S_W_HIT, S_W_RAND, S_WINDOW
    k = int(settings[S_WINDOW])
    pad = np.pad(q, k + 2)  # unknown (0) around the grid, so a window never leaves the array
    cap2 = ((k + 1) * grid.res) ** 2
    c, s = math.cos(th), math.sin(th)
    ll, n_match = 0.0, 0
    offs = np.arange(-k, k + 1)
    for ex0, ey0, fx0, fy0 in ends:
        ex, ey = x + c * ex0 - s * ey0, y + s * ex0 + c * ey0
        fx, fy = x + c * fx0 - s * fy0, y + s * fx0 + c * fy0
        inv = 1.0 / grid.res  # as the kernel computes it, so a point on a cell border falls on the same side
        ei, ej = math.floor((ey - grid.y0) * inv), math.floor((ex - grid.x0) * inv)
        fi, fj = math.floor((fy - grid.y0) * inv) - ei, math.floor((fx - grid.x0) * inv) - ej
        ii, jj = np.meshgrid(ei + offs, ej + offs, indexing="ij")
        inside = lambda a, b: (a >= 0) & (b >= 0) & (a < grid.height) & (b < grid.width)  # noqa: E731
        occ = np.where(inside(ii, jj), pad[np.clip(ii + k + 2, 0, pad.shape[0] - 1),
                                           np.clip(jj + k + 2, 0, pad.shape[1] - 1)], 0)
        fi2, fj2 = ii + fi, jj + fj
        free = np.where(inside(fi2, fj2), pad[np.clip(fi2 + k + 2, 0, pad.shape[0] - 1),
                                              np.clip(fj2 + k + 2, 0, pad.shape[1] - 1)], 0)
        ok = (occ >= settings[S_Q_OCC]) & (free < 0)
        ring = np.maximum(np.abs(ii - ei), np.abs(jj - ej))
        if ok.any():  # the kernel searches ring by ring and stops two rings past the first candidate
            ok &= ring <= ring[ok].min() + 1
        d2 = (grid.x0 + (jj + 0.5) * grid.res - ex) ** 2 + (grid.y0 + (ii + 0.5) * grid.res - ey) ** 2
        best = min(cap2, float(d2[ok].min())) if ok.any() else cap2
        n_match += best < cap2
        ll += math.log(settings[S_W_HIT] * math.exp(-best * 0.5 / settings[S_SIGMA] ** 2) + settings[S_W_RAND])
    return settings[S_TEMPER] * ll, n_match


def motion_log_density(px, py, pth, x, y, th, motion):
    c, s = math.cos(pth), math.sin(pth)
    d = np.array([c * (x - px) + s * (y - py), -s * (x - px) + c * (y - py), th - pth]) - motion.mean
    d[2] = wrap_angle(d[2])
    return float(-0.5 * d @ motion.cov_inv @ d)


def hill_climb(q, grid, x, y, th, ends, settings):
    from .proposal import S_MAX_ITER, S_REFINE, S_STEP_R, S_STEP_T
    best, n_best = field_log_likelihood(q, grid, x, y, th, ends, settings)
    st, sr, refinements = settings[S_STEP_T], settings[S_STEP_R], 0
    for _ in range(int(settings[S_MAX_ITER])):
        moves = [(st, 0, 0), (-st, 0, 0), (0, st, 0), (0, -st, 0), (0, 0, sr), (0, 0, -sr)]
        cand = [(x + a, y + b, th + r) + field_log_likelihood(q, grid, x + a, y + b, th + r, ends, settings)
                for a, b, r in moves]
        top = max(range(6), key=lambda m: (cand[m][3], -m))  # the first of equal bests, as the kernel keeps it
        if cand[top][3] > best:
            x, y, th, best, n_best = cand[top]
        else:
            refinements += 1
            if refinements > int(settings[S_REFINE]):
                break
            st, sr = st * 0.5, sr * 0.5
    return x, y, th, best, n_best


def scan_match(maps, grid, prior, ends, motion, eps, settings, poses, loglik, matched):
    """proposal.scan_match on (N, H, W) maps, one particle after the other."""
    from .proposal import S_MIN_MATCHED, S_SAMPLE_R, S_SAMPLE_T
    for p in range(maps.shape[0]):
        px, py, pth = prior[p]
        c, s = math.cos(pth), math.sin(pth)
        mu = motion.mean
        guess = (px + c * mu[0] - s * mu[1], py + s * mu[0] + c * mu[1], wrap_angle(pth + mu[2]))
        mx, my, mth, _, n = hill_climb(maps[p], grid, *guess, ends, settings)
        if len(ends) == 0 or n < settings[S_MIN_MATCHED] * len(ends):
            d = mu + motion.chol @ eps[p]
            x, y, th = px + c * d[0] - s * d[1], py + s * d[0] + c * d[1], wrap_angle(pth + d[2])
            poses[p] = (x, y, th)
            loglik[p] = field_log_likelihood(maps[p], grid, x, y, th, ends, settings)[0]
            matched[p] = 0
            continue
        st, sr = settings[S_SAMPLE_T], settings[S_SAMPLE_R]
        pts = np.array([(mx + a * st, my + b * st, mth + r * sr) for a in (-1, 0, 1) for b in (-1, 0, 1)
                        for r in (-1, 0, 1)])
        lw = np.array([field_log_likelihood(maps[p], grid, *pt, ends, settings)[0] +
                       motion_log_density(px, py, pth, *pt, motion) for pt in pts])
        w = np.exp(lw - lw.max())
        eta = w.sum()
        mean = (w[:, None] * pts).sum(0) / eta
        d = pts - mean
        cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / eta + np.diag([1e-8, 1e-8, 1e-10])
        x, y, th = mean + np.linalg.cholesky(cov) @ eps[p]
        poses[p] = (x, y, wrap_angle(th))
        loglik[p] = lw.max() + math.log(eta)
        matched[p] = 1


# -- GMapping's loop (proposal.gm_*) ------------------------------------------------------------------------------

def gm_score(q, hits, grid, x, y, th, ends, settings):
    """proposal.gm_score on an (H, W) map: each end point's neighbourhood as index arrays."""
    from .proposal import HIT_SCALE, S_HIT_Q, S_KERNEL, S_LIK_SIGMA, S_NULL_LIK, S_Q_OCC, S_SCORE_SIGMA
    k, q_occ, hit_q, res = int(settings[S_KERNEL]), settings[S_Q_OCC], settings[S_HIT_Q], grid.res
    unit, inv = res / HIT_SCALE, 1.0 / res
    c, s = math.cos(th), math.sin(th)

    def at(i, j):
        inside = (i >= 0) & (j >= 0) & (i < grid.height) & (j < grid.width)
        return np.where(inside, q[np.clip(i, 0, grid.height - 1), np.clip(j, 0, grid.width - 1)], 0)

    def occupied(i, j):
        inside = (i >= 0) & (j >= 0) & (i < grid.height) & (j < grid.width)
        held = inside & (hits[np.clip(i, 0, grid.height - 1), np.clip(j, 0, grid.width - 1), 2] > 0)
        return (at(i, j) >= q_occ) | ((hit_q > 0) & held & (at(i, j) > -hit_q))

    score, ll, n_match = 0.0, 0.0, 0
    offs = np.arange(-k, k + 1)
    for ex0, ey0, fx0, fy0 in ends:
        ex, ey = x + c * ex0 - s * ey0, y + s * ex0 + c * ey0
        fx, fy = x + c * fx0 - s * fy0, y + s * fx0 + c * fy0
        ei, ej = math.floor((ey - grid.y0) * inv), math.floor((ex - grid.x0) * inv)
        fi, fj = math.floor((fy - grid.y0) * inv) - ei, math.floor((fx - grid.x0) * inv) - ej
        ii, jj = np.meshgrid(ei + offs, ej + offs, indexing="ij")
        ok = occupied(ii, jj) & ~occupied(ii + fi, jj + fj)
        if not ok.any():
            ll += settings[S_NULL_LIK] / settings[S_LIK_SIGMA]
            continue
        i, j = ii[ok], jj[ok]
        dx = grid.x0 + (j + 0.5) * res + hits[i, j, 0] * unit - ex
        dy = grid.y0 + (i + 0.5) * res + hits[i, j, 1] * unit - ey
        best = float((dx * dx + dy * dy).min())
        score += math.exp(-best / settings[S_SCORE_SIGMA])
        ll -= best / settings[S_LIK_SIGMA]
        n_match += 1
    return score, ll, n_match


def gm_optimize(q, hits, grid, x, y, th, ends, settings):
    from .proposal import S_MAX_ITER, S_REFINE, S_STEP_R, S_STEP_T
    cur, best = gm_score(q, hits, grid, x, y, th, ends, settings)[0], -1.0
    st, sr, refinement = settings[S_STEP_T], settings[S_STEP_R], 0
    for _ in range(int(settings[S_MAX_ITER])):
        if best >= cur:
            refinement, st, sr = refinement + 1, st * 0.5, sr * 0.5
        best = cur
        moves = [(st, 0.0, 0.0), (-st, 0.0, 0.0), (0.0, -st, 0.0), (0.0, st, 0.0), (0.0, 0.0, sr), (0.0, 0.0, -sr)]
        scores = [gm_score(q, hits, grid, x + a, y + b, th + r, ends, settings)[0] for a, b, r in moves]
        top = max(range(6), key=lambda m: (scores[m], -m))  # the first of equal bests, as the kernel keeps it
        if scores[top] > cur:
            cur = scores[top]
            x, y, th = x + moves[top][0], y + moves[top][1], th + moves[top][2]
        if not (cur > best or refinement < int(settings[S_REFINE])):
            break
    return x, y, wrap_angle(th), cur


def gm_match(maps, hits, grid, poses, ends, settings, loglik, matched):
    """proposal.gm_match on (N, H, W) maps, one particle after the other."""
    from .proposal import S_MIN_MATCHED
    for p in range(maps.shape[0]):
        x, y, th, _ = gm_optimize(maps[p], hits[p], grid, *poses[p], ends, settings)
        _, ll, n = gm_score(maps[p], hits[p], grid, x, y, th, ends, settings)
        if len(ends) and n >= settings[S_MIN_MATCHED] * len(ends):
            poses[p], matched[p] = (x, y, th), 1
        else:
            ll, matched[p] = gm_score(maps[p], hits[p], grid, *poses[p], ends, settings)[1], 0
        loglik[p] = ll


def hit_update(hits, grid, poses, ends):
    """proposal.hit_update, one end point after the other."""
    from .proposal import HIT_CAP, HIT_SCALE
    unit = grid.res / HIT_SCALE
    for p in range(hits.shape[0]):
        x, y, th = poses[p]
        c, s = math.cos(th), math.sin(th)
        for ex0, ey0, _, _ in ends:
            ex, ey = x + c * ex0 - s * ey0, y + s * ex0 + c * ey0
            inv = 1.0 / grid.res  # as the kernel computes it
            i, j = math.floor((ey - grid.y0) * inv), math.floor((ex - grid.x0) * inv)
            if not (0 <= i < grid.height and 0 <= j < grid.width):
                continue
            h = hits[p, i, j]
            n = min(int(h[2]) + 1, HIT_CAP)
            o = np.array([(ex - grid.x0 - (j + 0.5) * grid.res) / unit, (ey - grid.y0 - (i + 0.5) * grid.res) / unit])
            h[0], h[1] = (round(float(h[0] + (o[0] - h[0]) / n)), round(float(h[1] + (o[1] - h[1]) / n)))
            h[2] = n
