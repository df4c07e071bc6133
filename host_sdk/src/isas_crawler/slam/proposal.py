"""Scan matching for dense scans (a laser), as numba kernels; the obvious version of each is in reference.py. Two
ways, Proposal.kind: "gmapping" (the default for dense scans), GMapping's own loop as openslam's gridslamprocessor
runs it (gm_match, at the end of this file: each particle's motion sample hill-climbed on its own map against the
cells' mean end points, weighted by the likelihood at the match), and "scan_match", the improved proposal of
Grisetti, Stachniss and Burgard 2007 ("Improved techniques for grid mapping with Rao-Blackwellized particle
filters", IEEE T-RO 23(1)) as the paper writes it, described here:

Per particle, from its pose x_{t-1} and the odometry step u ~ N(mean, cov) (body frame):
  1. the odometry guess x' = x_{t-1} + mean;
  2. the scan's beam end points matched against the particle's own map from x' by hill climbing on the
     likelihood field: log p(z | m, x) = temper * sum_k log(w_hit exp(-d_k^2 / (2 sigma^2)) + w_rand), d_k the
     distance from end point k to the nearest occupied cell (q >= q_occ) within `window` cells whose neighbour one
     cell back along the beam is free (q < 0), capped at the window (GMapping's matcher; the free-cell test keeps
     an end point from matching the far side of a wall);
  3. around the mode x^, K = 27 points x_j on a 3 x 3 x 3 grid (+-sample_t, +-sample_r): w_j = p(z | m, x_j)
     p(x_j | x_{t-1}, u); the Gaussian N(mu, Sigma) fitted to them (weighted mean and covariance) is the proposal,
     the particle's pose is drawn from it and its weight multiplied by the normaliser eta = sum_j w_j;
  4. when the match fails (fewer than min_matched of the beams find a cell, as on a map still empty), the pose is
     drawn from the motion model and weighted by p(z | m, x) alone.
The caller resamples adaptively on N_eff and updates the maps from the new poses (kernels.scan_update, map only).

Arrays: maps (N, L) tiled int8 (kernels.py); grid: grid.GridGeometry; prior: (N, 3) poses x_{t-1}; ends: (B, 4)
per valid beam, the end point (ex, ey) and the point one cell back along the beam (fx, fy), body frame; motion:
a Motion record; eps: (N, 3) standard normals; settings: Proposal.vector(); poses: (N, 3) out; loglik: (N,) out
(log eta, or log p(z | m, x) after a failed match); matched: (N,) out, 1 when the match succeeded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .end_points import HIT_CAP, HIT_SCALE, hit_at, particle  # noqa: F401 (HIT_CAP: the mean end points' cap)
from .grid import TILE_MASK, TILE_SHIFT

(S_WINDOW, S_SIGMA, S_W_HIT, S_W_RAND, S_TEMPER, S_Q_OCC, S_STEP_T, S_STEP_R, S_REFINE, S_MAX_ITER, S_SAMPLE_T,
 S_SAMPLE_R, S_MIN_MATCHED, S_KERNEL, S_SCORE_SIGMA, S_LIK_SIGMA, S_NULL_LIK, S_HIT_Q, S_COUNT) = range(19)

PROPOSALS = ("auto", "odometry", "scan_match", "gmapping")
DENSE_BEAMS = 32  # "auto": scan matching for scans of at least this many beams (a laser), odometry for fewer


class Motion(NamedTuple):
    """The odometry step's Gaussian as the kernels take it: mean (3,), the inverse covariance (3, 3) and a lower
    Cholesky factor (3, 3) of the covariance (fastslam.cholesky_psd)."""

    mean: np.ndarray
    cov_inv: np.ndarray
    chol: np.ndarray


@dataclass(frozen=True)
class Proposal:
    """How particles are moved and weighted. kind "odometry": sample the motion model, weight by the scan (the
    report's filter); "scan_match": the improved proposal above; "gmapping": GMapping's own loop (gm_match below:
    each particle's motion sample hill-climbed on its own map, weighted by the likelihood at the match);
    "auto" (default): gmapping for dense scans (at least DENSE_BEAMS beams), odometry otherwise.

    gmapping's fields: kernel (cells each side searched for an end point's cell), score_sigma (m^2: a beam scores
    exp(-d^2 / score_sigma), GMapping's sigma), lik_sigma and null_lik (the weight: -d^2 / lik_sigma a matched
    beam, null_lik / lik_sigma one that found no cell, GMapping's lsigma and nullLikelihood), ogain (the summed
    log-likelihood is divided by ogain * N before it enters the weights, GMapping's obsSigmaGain), and step_t,
    step_r, refine (GMapping's lstep, astep, iterations), max_iter, q_occ, min_matched as below; hit_q
    (log-odds steps, 0: off): a cell that holds end points counts as occupied for the match while its log-odds
    is above -hit_q, not only at q_occ and above (GMapping counts a cell hit by a tenth of the beams that reached
    it; beams that pass a wall at a slant carve its cells below zero here).

    window (cells), sigma (m), w_hit, w_rand, temper: the likelihood field; q_occ: a cell at or above this
    log-odds step counts as occupied; step_t (m), step_r (rad): the hill climb's first steps, halved `refine` times
    when no move improves (at most max_iter moves); sample_t, sample_r: the spacing of the points around the mode;
    min_matched: the share of beams that must find a cell for the match to count."""

    kind: str = "auto"
    window: int = 2
    sigma: float = 0.1
    w_hit: float = 0.95
    w_rand: float = 0.05
    temper: float = 0.3
    q_occ: int = 1
    step_t: float = 0.05
    step_r: float = 0.05
    refine: int = 5
    max_iter: int = 200
    sample_t: float = 0.02
    sample_r: float = 0.01
    min_matched: float = 0.3
    kernel: int = 1
    score_sigma: float = 0.05
    lik_sigma: float = 0.075
    null_lik: float = -0.5
    ogain: float = 3.0
    hit_q: int = 40

    def __post_init__(self):
        if self.kind not in PROPOSALS:
            raise ValueError(f"proposal kind must be one of {PROPOSALS}, got {self.kind!r}")
        if not (0 <= self.window <= 3 and self.sigma > 0 and 0 < self.w_hit <= 1 and 0 < self.w_rand <= 1):
            raise ValueError("proposal: need 0 <= window <= 3 cells, sigma > 0, w_hit and w_rand in (0, 1]")
        if not (0 < self.temper <= 1 and 1 <= self.q_occ <= 127):
            raise ValueError("proposal: temper must lie in (0, 1], q_occ in [1, 127]")
        if not (self.step_t > 0 and self.step_r > 0 and self.refine >= 0 and self.max_iter >= 1):
            raise ValueError("proposal: step_t and step_r must be > 0, refine >= 0, max_iter >= 1")
        if not (self.sample_t > 0 and self.sample_r > 0 and 0 <= self.min_matched <= 1):
            raise ValueError("proposal: sample_t, sample_r > 0 and min_matched in [0, 1]")
        if not (0 <= self.kernel <= 3 and self.score_sigma > 0 and self.lik_sigma > 0 and self.null_lik <= 0
                and self.ogain > 0):
            raise ValueError("proposal: need 0 <= kernel <= 3, score_sigma, lik_sigma, ogain > 0, null_lik <= 0")
        if not 0 <= self.hit_q <= 128:
            raise ValueError(f"proposal: hit_q must lie in [0, 128] log-odds steps, got {self.hit_q!r}")

    def method(self, n_beams: int) -> str:
        """How a scan of n_beams is used: "odometry", "scan_match" or "gmapping" (kind "auto": gmapping for a
        dense scan)."""
        if self.kind == "auto":
            return "gmapping" if n_beams >= DENSE_BEAMS else "odometry"
        return self.kind

    def matches(self, n_beams: int) -> bool:
        """Whether a scan of n_beams is matched."""
        return self.method(n_beams) != "odometry"

    def vector(self) -> np.ndarray:
        v = np.zeros(S_COUNT)
        v[S_WINDOW], v[S_SIGMA], v[S_W_HIT], v[S_W_RAND], v[S_TEMPER] = (self.window, self.sigma, self.w_hit,
                                                                         self.w_rand, self.temper)
        v[S_Q_OCC], v[S_STEP_T], v[S_STEP_R], v[S_REFINE], v[S_MAX_ITER] = (self.q_occ, self.step_t, self.step_r,
                                                                            self.refine, self.max_iter)
        v[S_SAMPLE_T], v[S_SAMPLE_R], v[S_MIN_MATCHED] = self.sample_t, self.sample_r, self.min_matched
        v[S_KERNEL], v[S_SCORE_SIGMA], v[S_LIK_SIGMA], v[S_NULL_LIK] = (self.kernel, self.score_sigma, self.lik_sigma,
                                                                        self.null_lik)
        v[S_HIT_Q] = self.hit_q
        return v


def scan_ends(beams, ranges, res):
    """(B', 4) end points and one-cell-back points (body frame) of the beams with an echo: a reading within the
    beam's [min_range, max_range). beams: a beams.beam_array. The back point lies sqrt(2) res before the end, so it
    is at least a whole cell away along x or y and always falls in another cell than the end point (at res
    back, a diagonal beam's back point often shares the end's cell, and the free-cell test then rejected the
    end's own cell: a 3 cm bias on a synthetic room)."""
    from .beams import B_ANGLE, B_MAX, B_MIN, B_X, B_Y
    z = np.asarray(ranges, dtype=np.float64)
    ok = np.isfinite(z) & (z >= beams[:, B_MIN]) & (z < beams[:, B_MAX]) & (z > 2 * res)
    b, z = beams[ok], z[ok]
    c, s = np.cos(b[:, B_ANGLE]), np.sin(b[:, B_ANGLE])
    back = z - math.sqrt(2.0) * res
    return np.column_stack([b[:, B_X] + c * z, b[:, B_Y] + s * z, b[:, B_X] + c * back, b[:, B_Y] + s * back])


@njit(cache=True, inline="always")
def _cell(cells, grid, i, j):
    """q of cell (i, j), 0 (unknown) outside the grid."""
    if i < 0 or j < 0 or i >= grid.height or j >= grid.width:
        return 0
    return cells[((i >> TILE_SHIFT) * grid.tw << (2 * TILE_SHIFT)) + ((i & TILE_MASK) << TILE_SHIFT)
                 + ((j >> TILE_SHIFT) << (2 * TILE_SHIFT)) + (j & TILE_MASK)]


@njit(cache=True, inline="always")
def _end_cell(grid, x, y, c, s, ends, b, inv):
    """End point b of a scan from pose (x, y), (c, s) the heading's cos and sin: its map position (ex, ey), its cell
    (ei, ej) and the offset (fi, fj) to the cell of its point one step back along the beam."""
    ex = x + c * ends[b, 0] - s * ends[b, 1]
    ey = y + s * ends[b, 0] + c * ends[b, 1]
    fx = x + c * ends[b, 2] - s * ends[b, 3]
    fy = y + s * ends[b, 2] + c * ends[b, 3]
    ei = int(math.floor((ey - grid.y0) * inv))
    ej = int(math.floor((ex - grid.x0) * inv))
    return ex, ey, ei, ej, int(math.floor((fy - grid.y0) * inv)) - ei, int(math.floor((fx - grid.x0) * inv)) - ej


@njit(cache=True)
def field_log_likelihood(cells, grid, x, y, th, ends, settings):
    """(log p(z | m, pose) of the likelihood field, beams that found a cell) for one pose."""
    k = int(settings[S_WINDOW])
    q_occ = int(settings[S_Q_OCC])
    inv2s2 = 0.5 / (settings[S_SIGMA] * settings[S_SIGMA])
    w_hit, w_rand = settings[S_W_HIT], settings[S_W_RAND]
    cap2 = ((k + 1) * grid.res) ** 2
    c, s = math.cos(th), math.sin(th)
    inv = 1.0 / grid.res
    ll = 0.0
    n_match = 0
    for b in range(ends.shape[0]):
        ex, ey, ei, ej, fi, fj = _end_cell(grid, x, y, c, s, ends, b, inv)
        best = cap2
        found = k  # ring by ring (ring r: the cells r steps away in x or y): once ring f holds a candidate, ring
        for r in range(k + 1):  # f + 1 may hold a nearer one but ring f + 2 cannot (for f <= 1: (f + 1/2) sqrt 2
            if r > found + 1:  # <= f + 3/2), so the search stops there, with the same nearest cell as a full one
                break
            for di in range(-r, r + 1):
                step = 1 if di == -r or di == r else 2 * r  # inner rows: only the ring's two ends
                for dj in range(-r, r + 1, max(step, 1)):
                    i, j = ei + di, ej + dj
                    if _cell(cells, grid, i, j) >= q_occ and _cell(cells, grid, i + fi, j + fj) < 0:
                        dx = grid.x0 + (j + 0.5) * grid.res - ex
                        dy = grid.y0 + (i + 0.5) * grid.res - ey
                        best = min(best, dx * dx + dy * dy)
                        found = min(found, r)
        if best < cap2:
            n_match += 1
        ll += math.log(w_hit * math.exp(-best * inv2s2) + w_rand)
    return settings[S_TEMPER] * ll, n_match


@njit(cache=True, inline="always")
def motion_log_density(px, py, pth, x, y, th, motion):
    """log N(d; mean, cov) up to its constant, d the body-frame step from (px, py, pth) to (x, y, th)."""
    c, s = math.cos(pth), math.sin(pth)
    dx, dy = x - px, y - py
    d0 = c * dx + s * dy - motion.mean[0]
    d1 = -s * dx + c * dy - motion.mean[1]
    d2 = (th - pth - motion.mean[2] + math.pi) % (2.0 * math.pi) - math.pi
    m = motion.cov_inv
    return -0.5 * (d0 * (m[0, 0] * d0 + m[0, 1] * d1 + m[0, 2] * d2) + d1 * (m[1, 0] * d0 + m[1, 1] * d1 +
                   m[1, 2] * d2) + d2 * (m[2, 0] * d0 + m[2, 1] * d1 + m[2, 2] * d2))


@njit(cache=True)
def hill_climb(cells, grid, x, y, th, ends, settings):
    """GMapping's matcher: from (x, y, th), move by +-step along x, y or theta to the best of the six neighbours
    while one improves the likelihood field; when none does, halve the steps (`refine` times). Returns the mode
    (x, y, th), its log-likelihood and its matched beam count."""
    best, n_best = field_log_likelihood(cells, grid, x, y, th, ends, settings)
    st, sr = settings[S_STEP_T], settings[S_STEP_R]
    refinements = 0
    for _ in range(int(settings[S_MAX_ITER])):
        bx, by, bth, bl, bn = x, y, th, best, n_best
        for m in range(6):
            cx = x + (st if m == 0 else -st if m == 1 else 0.0)
            cy = y + (st if m == 2 else -st if m == 3 else 0.0)
            cth = th + (sr if m == 4 else -sr if m == 5 else 0.0)
            ll, n = field_log_likelihood(cells, grid, cx, cy, cth, ends, settings)
            if ll > bl:
                bx, by, bth, bl, bn = cx, cy, cth, ll, n
        if bl > best:
            x, y, th, best, n_best = bx, by, bth, bl, bn
        else:
            refinements += 1
            if refinements > int(settings[S_REFINE]):
                break
            st *= 0.5
            sr *= 0.5
    return x, y, th, best, n_best


@njit(cache=True, inline="always")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def propose_one(cells, grid, px, py, pth, ends, motion, e0, e1, e2, settings):
    """One particle's improved proposal: (x, y, th, log weight increment, matched)."""
    mu = motion.mean
    c, s = math.cos(pth), math.sin(pth)
    gx, gy, gth = px + c * mu[0] - s * mu[1], py + s * mu[0] + c * mu[1], _wrap(pth + mu[2])
    mx, my, mth, _, n_match = hill_climb(cells, grid, gx, gy, gth, ends, settings)
    if ends.shape[0] == 0 or n_match < settings[S_MIN_MATCHED] * ends.shape[0]:
        ch = motion.chol
        d0 = mu[0] + ch[0, 0] * e0 + ch[0, 1] * e1 + ch[0, 2] * e2
        d1 = mu[1] + ch[1, 0] * e0 + ch[1, 1] * e1 + ch[1, 2] * e2
        d2 = mu[2] + ch[2, 0] * e0 + ch[2, 1] * e1 + ch[2, 2] * e2
        x, y, th = px + c * d0 - s * d1, py + s * d0 + c * d1, _wrap(pth + d2)
        ll, _ = field_log_likelihood(cells, grid, x, y, th, ends, settings)
        return x, y, th, ll, False
    st, sr = settings[S_SAMPLE_T], settings[S_SAMPLE_R]
    lw = np.empty(27)
    pts = np.empty((27, 3))
    k = 0
    for a in range(-1, 2):
        for b in range(-1, 2):
            for r in range(-1, 2):
                x, y, th = mx + a * st, my + b * st, mth + r * sr
                ll, _ = field_log_likelihood(cells, grid, x, y, th, ends, settings)
                lw[k] = ll + motion_log_density(px, py, pth, x, y, th, motion)
                pts[k, 0], pts[k, 1], pts[k, 2] = x, y, th
                k += 1
    top = lw.max()
    eta = 0.0
    m0 = m1 = m2 = 0.0
    for k in range(27):
        w = math.exp(lw[k] - top)
        lw[k] = w
        eta += w
        m0 += w * pts[k, 0]
        m1 += w * pts[k, 1]
        m2 += w * pts[k, 2]
    m0, m1, m2 = m0 / eta, m1 / eta, m2 / eta
    cov = np.zeros((3, 3))
    for k in range(27):
        d = (pts[k, 0] - m0, pts[k, 1] - m1, pts[k, 2] - m2)
        for u in range(3):
            for v in range(3):
                cov[u, v] += lw[k] * d[u] * d[v] / eta
    cov[0, 0] += 1e-8
    cov[1, 1] += 1e-8
    cov[2, 2] += 1e-10
    l00 = math.sqrt(cov[0, 0])
    l10 = cov[1, 0] / l00
    l20 = cov[2, 0] / l00
    l11 = math.sqrt(max(cov[1, 1] - l10 * l10, 1e-16))
    l21 = (cov[2, 1] - l20 * l10) / l11
    l22 = math.sqrt(max(cov[2, 2] - l20 * l20 - l21 * l21, 1e-16))
    x = m0 + l00 * e0
    y = m1 + l10 * e0 + l11 * e1
    th = _wrap(m2 + l20 * e0 + l21 * e1 + l22 * e2)
    return x, y, th, top + math.log(eta), True


@njit(cache=True, parallel=True)
def scan_match(maps, grid, prior, ends, motion, eps, settings, poses, loglik, matched):
    """The improved proposal for every particle (parallel over particles): poses, loglik and matched out."""
    for p in prange(maps.shape[0]):
        x, y, th, ll, ok = propose_one(maps[p], grid, prior[p, 0], prior[p, 1], prior[p, 2], ends, motion,
                                       eps[p, 0], eps[p, 1], eps[p, 2], settings)
        poses[p, 0], poses[p, 1], poses[p, 2] = x, y, th
        loglik[p] = ll
        matched[p] = 1 if ok else 0


# -- GMapping's loop (Grisetti et al. 2007 as openslam's gridslamprocessor runs it) --------------------------------
# Per particle: the pose drawn from the motion model is the start of a hill climb on the particle's own map (the
# score: sum over beams of exp(-d^2 / score_sigma), d from the end point to the mean end point of the nearest cell
# of its (2 kernel + 1)^2 neighbourhood that is occupied and whose cell one step back along the beam is not); the
# match replaces the pose when min_matched of the beams found a cell; the weight grows by the likelihood at the
# final pose (sum of -d^2 / lik_sigma, null_lik / lik_sigma for a beam that found none), tempered by the caller
# (1 / (ogain N), GMapping's normalise). Each map keeps, beside its log-odds, the mean end point of every cell (x
# and y offsets from the cell's centre in units of res / HIT_SCALE, the count of hits, capped at HIT_CAP), so
# matching is not limited to cell centres. They live in copy-on-write tiles (end_points.py): `hits` below is one
# particle's (EndPoints.of), in gm_match all particles' (EndPoints.arrays), or plain grids (end_points.py).


@njit(cache=True, inline="always")
def _gm_occupied(cells, hits, grid, i, j, q_occ, hit_q):
    """Whether cell (i, j) counts as occupied for the match: q >= q_occ, or (hit_q > 0) it holds end points and
    q > -hit_q."""
    q = _cell(cells, grid, i, j)
    if q >= q_occ:
        return True
    return hit_q > 0 and q > -hit_q and 0 <= i < grid.height and 0 <= j < grid.width and hit_at(hits, grid, i, j,
                                                                                               2) > 0


@njit(cache=True, inline="always")
def _gm_candidates(cells, hits, grid, ei, ej, fi, fj, k, q_occ, hit_q, unit, px, py):
    """gm_score's candidates for an end point in cell (ei, ej) whose point one step back lies (fi, fj) cells off:
    the mean end points (px[m], py[m]) of the cells of its neighbourhood that count as occupied and whose cell one
    step back does not, in gm_score's order. Returns their count."""
    n = 0
    for di in range(-k, k + 1):
        for dj in range(-k, k + 1):
            i, j = ei + di, ej + dj
            if (_gm_occupied(cells, hits, grid, i, j, q_occ, hit_q)
                    and not _gm_occupied(cells, hits, grid, i + fi, j + fj, q_occ, hit_q)):
                px[n] = grid.x0 + (j + 0.5) * grid.res + hit_at(hits, grid, i, j, 0) * unit
                py[n] = grid.y0 + (i + 0.5) * grid.res + hit_at(hits, grid, i, j, 1) * unit
                n += 1
    return n


CACHE_WAYS = 4  # gm_score_cached keeps each beam's candidates for this many cell configurations, the least
# recently used replaced: the climb's six moves about a pose seldom put one beam in more than four


@njit(cache=True)
def gm_cache(n_beams, kernel, ways=CACHE_WAYS):
    """A fresh cache for gm_score_cached: keys (B, W, 4) int64 (end cell and back offset), counts (B, V) int64
    (-1: empty), px and py (B, V, M) float64 (the candidates' mean end points), used (B, V) int64 (the evaluation
    that used the way last) and clock (1,) int64 (evaluations so far); W = ways, V = max(ways, 1) (ways 0: no
    reuse, every evaluation finds its candidates again, as without a cache), M = (2 kernel + 1)^2 at most."""
    m = (2 * kernel + 1) ** 2
    v = max(ways, 1)
    return (np.zeros((n_beams, ways, 4), dtype=np.int64), np.full((n_beams, v), -1, dtype=np.int64),
            np.empty((n_beams, v, m)), np.empty((n_beams, v, m)), np.zeros((n_beams, v), dtype=np.int64),
            np.zeros(1, dtype=np.int64))


@njit(cache=True)
def gm_score_cached(cells, hits, grid, x, y, th, ends, settings, cache):
    """gm_score (the same sums, bit for bit) on one map with a cache (gm_cache) of each beam's candidates: a beam
    whose end cell and back offset are those of an evaluation its cache's ways still hold on this map reuses their
    mean end points and only measures its distance to them. The hill climb's later steps are below a cell, so
    most beams keep their cells from one evaluation to the next. A cache belongs to one map and one scan."""
    keys, counts, px, py, used, clock = cache
    clock[0] += 1
    k = int(settings[S_KERNEL])
    q_occ = int(settings[S_Q_OCC])
    hit_q = int(settings[S_HIT_Q])
    inv_ss = 1.0 / settings[S_SCORE_SIGMA]
    inv_ls = 1.0 / settings[S_LIK_SIGMA]
    unit = grid.res / HIT_SCALE
    c, s = math.cos(th), math.sin(th)
    inv = 1.0 / grid.res
    score = 0.0
    ll = 0.0
    n_match = 0
    for b in range(ends.shape[0]):
        ex, ey, ei, ej, fi, fj = _end_cell(grid, x, y, c, s, ends, b, inv)
        w = -1
        for v in range(keys.shape[1]):
            if (counts[b, v] >= 0 and keys[b, v, 0] == ei and keys[b, v, 1] == ej and keys[b, v, 2] == fi
                    and keys[b, v, 3] == fj):
                w = v
                break
        if w < 0:  # a miss: into the least recently used way (an empty one first)
            w = 0
            for v in range(1, keys.shape[1]):
                if used[b, v] < used[b, w]:
                    w = v
            counts[b, w] = _gm_candidates(cells, hits, grid, ei, ej, fi, fj, k, q_occ, hit_q, unit, px[b, w],
                                          py[b, w])
            if keys.shape[1]:
                keys[b, w, 0], keys[b, w, 1], keys[b, w, 2], keys[b, w, 3] = ei, ej, fi, fj
        used[b, w] = clock[0]
        best = math.inf
        for m in range(counts[b, w]):
            dx = px[b, w, m] - ex
            dy = py[b, w, m] - ey
            best = min(best, dx * dx + dy * dy)
        if best < math.inf:
            score += math.exp(-best * inv_ss)
            ll -= best * inv_ls
            n_match += 1
        else:
            ll += settings[S_NULL_LIK] * inv_ls
    return score, ll, n_match


@njit(cache=True)
def gm_score(cells, hits, grid, x, y, th, ends, settings):
    """(score, log-likelihood, beams that found a cell) of one pose: the sums described above (gm_score_cached with
    a fresh cache)."""
    cache = gm_cache(ends.shape[0], int(settings[S_KERNEL]), 0)
    return gm_score_cached(cells, hits, grid, x, y, th, ends, settings, cache)


@njit(cache=True)
def gm_optimize(cells, hits, grid, x, y, th, ends, settings, ways=CACHE_WAYS):
    """GMapping's ScanMatcher::optimize: from (x, y, th), the best of the six moves +-step in map x, y and heading
    replaces the pose while it raises the score; when none does, the steps halve, until they have halved `refine`
    times and no move helps (at most max_iter rounds). Returns the pose and its score. Every evaluation is
    gm_score's (through gm_score_cached, one cache of `ways` ways for the climb)."""
    cache = gm_cache(ends.shape[0], int(settings[S_KERNEL]), ways)
    cur = gm_score_cached(cells, hits, grid, x, y, th, ends, settings, cache)[0]
    best = -1.0
    st, sr = settings[S_STEP_T], settings[S_STEP_R]
    refinement = 0
    for _ in range(int(settings[S_MAX_ITER])):
        if best >= cur:
            refinement += 1
            st *= 0.5
            sr *= 0.5
        best = cur
        bx, by, bth = x, y, th
        for m in range(6):
            cx = x + (st if m == 0 else -st if m == 1 else 0.0)
            cy = y + (-st if m == 2 else st if m == 3 else 0.0)
            cth = th + (sr if m == 4 else -sr if m == 5 else 0.0)
            sc = gm_score_cached(cells, hits, grid, cx, cy, cth, ends, settings, cache)[0]
            if sc > cur:
                cur, bx, by, bth = sc, cx, cy, cth
        x, y, th = bx, by, bth
        if not (cur > best or refinement < int(settings[S_REFINE])):
            break
    return x, y, _wrap(th), cur


@njit(cache=True, parallel=True)
def gm_match(maps, hits, grid, poses, ends, settings, loglik, matched, ways=CACHE_WAYS):
    """GMapping's scanMatch for every particle (parallel over particles): poses (the motion samples) in, the matched
    poses out where the match held; loglik: the likelihood at the final pose (untempered); matched: 1 or 0. ways:
    the climb's cache (gm_cache; 0 for none, the same results slower, for benchmarks)."""
    n_min = settings[S_MIN_MATCHED] * ends.shape[0]
    for p in prange(maps.shape[0]):
        h = particle(hits, p)
        x, y, th, _ = gm_optimize(maps[p], h, grid, poses[p, 0], poses[p, 1], poses[p, 2], ends, settings, ways)
        _, ll, n = gm_score(maps[p], h, grid, x, y, th, ends, settings)
        if ends.shape[0] > 0 and n >= n_min:
            poses[p, 0], poses[p, 1], poses[p, 2] = x, y, th
            matched[p] = 1
        else:
            _, ll, n = gm_score(maps[p], h, grid, poses[p, 0], poses[p, 1], poses[p, 2], ends, settings)
            matched[p] = 0
        loglik[p] = ll
