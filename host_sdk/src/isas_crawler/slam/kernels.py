"""numba kernels of the grid FastSLAM, over plain arrays. reference.py holds the obvious version of each.

poses: (N, 3) float64 [x, y, theta]; maps: (N, L) int8 log-odds in 8 x 8 tiles (grid.py: a cone's cells then share
a few cache lines, where row-major rows would cost one cache miss per row), then one flag byte per tile (1: the
tile may hold an occupied cell; 0: it holds none, so a no-echo cone or a free run skips it unread), then padding to
a whole cache line; each row starts on one (grid.zeros_maps), so a tile is one line. grid: a grid.GridGeometry
(height, width: the grid's cells; tw: tiles per tile row; x0, y0, res); beams: (B, 8) (beams.py); ranges: (B,) with
NaN for no echo; model: a sensor_model.ModelArrays (params: the SensorModel vector, prob: p(m_i) per int8 value,
mode: the likelihood).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .grid import TILE, TILE_MASK, TILE_SHIFT
from .memory import prefetch, stream_copy
from .beams import B_ANGLE, B_K, B_MAX, B_MIN, B_SIGMA0, B_TAN_HALF, B_X, B_Y
from .sensor_model import (MODE_HEURISTIC, MODE_SONAR, P_BAND_K, P_BAND_MIN, P_CAP_K, P_CARVE_TAN, P_CELL_VAR,
                           P_CLEAR_RANGE, P_FREE_RANGE,
                           P_LAMBDA_SHORT, P_NOECHO_FREE_RANGE, P_P_NOECHO_CLEAR, P_P_NOECHO_OBSTACLE, P_Q_FREE,
                           P_OCC_WIDTH, P_Q_CONFIRMED, P_Q_GUARD, P_Q_MAX, P_Q_OCC, P_TEMPER, P_W_HIT, P_W_LONG,
                           P_W_NEW, P_W_OBLIQUE, P_W_RAND, P_W_SHORT, P_W_TENTATIVE, P_FACE_COS2, P_W_FACE,
                           FACE_LINE, FACE_MIN_CELLS, FACE_WINDOW)

_EPS_A = 1e-12
SCAN_CHUNKS = 64  # scan_update splits the particles into this many chunks (a scratch each, any thread count)
_A_EXACT = 1e-6  # a half-plane's a above this: its bound dx = k0 + k1 dy is exact to about 1e-9 m
_EPS_X = 1e-7  # metres: cells within this of a row's computed bound get the exact in_cone test
NO_FACING = -2.0  # _cone_nearest's cos2 for any cell, facing the beam or not (a cosine is >= -1)
_W_EXACT = 1e-4  # metres: rows where the range disk is narrower than this are tested cell by cell
_SQRT_2PI = math.sqrt(2.0 * math.pi)
_BIG = 1e300  # a row bound that never binds


@njit(cache=True)
def tile_row(i, tw):
    """Offset of row i's first cell in the tiled layout (tile_col(j) adds column j)."""
    return ((i >> TILE_SHIFT) * tw << (2 * TILE_SHIFT)) + ((i & TILE_MASK) << TILE_SHIFT)


@njit(cache=True)
def tile_col(j):
    return ((j >> TILE_SHIFT) << (2 * TILE_SHIFT)) + (j & TILE_MASK)


@njit(cache=True, inline="always")
def wrap_angle(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, inline="always")
def _step_pose(poses, i, d0, d1, d2):
    """Pose i moved by the body-frame step (d0, d1, d2): translate, then rotate."""
    c = math.cos(poses[i, 2])
    s = math.sin(poses[i, 2])
    poses[i, 0] += c * d0 - s * d1
    poses[i, 1] += s * d0 + c * d1
    poses[i, 2] = wrap_angle(poses[i, 2] + d2)


@njit(cache=True)
def propagate(poses, eps, mean, chol):
    """Sample the motion model in place: delta = mean + chol @ eps_i (body frame), then translate, then rotate:
    x' = x + cos(th) dx - sin(th) dy, y' = y + sin(th) dx + cos(th) dy, th' = wrap(th + dth).
    One thread: about 20 ns a particle, less than waking the thread pool costs."""
    for i in range(poses.shape[0]):
        _step_pose(poses, i,
                   mean[0] + chol[0, 0] * eps[i, 0] + chol[0, 1] * eps[i, 1] + chol[0, 2] * eps[i, 2],
                   mean[1] + chol[1, 0] * eps[i, 0] + chol[1, 1] * eps[i, 1] + chol[1, 2] * eps[i, 2],
                   mean[2] + chol[2, 0] * eps[i, 0] + chol[2, 1] * eps[i, 1] + chol[2, 2] * eps[i, 2])


@njit(cache=True)
def propagate_each(poses, eps, means, chol):
    """propagate with a mean per particle (means (N, 3)): each particle's step through its own motion errors
    (FastSLAM's gyro and gait states)."""
    for i in range(poses.shape[0]):
        _step_pose(poses, i,
                   means[i, 0] + chol[0, 0] * eps[i, 0] + chol[0, 1] * eps[i, 1] + chol[0, 2] * eps[i, 2],
                   means[i, 1] + chol[1, 0] * eps[i, 0] + chol[1, 1] * eps[i, 1] + chol[1, 2] * eps[i, 2],
                   means[i, 2] + chol[2, 0] * eps[i, 0] + chol[2, 1] * eps[i, 1] + chol[2, 2] * eps[i, 2])


@njit(cache=True, inline="always")
def in_cone(dx, dy, ca, sa, tan_half, half_width, r_cap2):
    """Cell centre at offset (dx, dy) from the sensor lies in the cone: in front, |across| <= max(along
    tan(half), half_width) (half a cell, so a laser-narrow beam still covers one cell), and within r_cap."""
    along = dx * ca + dy * sa
    across = dy * ca - dx * sa
    return along >= 0.0 and abs(across) <= max(along * tan_half, half_width) and dx * dx + dy * dy <= r_cap2


@njit(cache=True, inline="always")
def half_cos(tan_half):
    """cos(half) of a cone from tan(half), without trigonometry: 1 / sqrt(1 + tan^2)."""
    return 1.0 / math.sqrt(1.0 + tan_half * tan_half)


@njit(cache=True, inline="always")
def cone_extent(ca, sa, tan_half, r_cap):
    """Bounding box (xlo, xhi, ylo, yhi) of the wedge up to r_cap, relative to its apex, for a beam along
    (ca, sa) = (cos, sin) of its angle: the apex, the arc's ends, and the arc's points at 0, 90, 180 and 270
    degrees when the arc holds them (a direction lies in the arc when its cosine to the axis is >= cos(half)).
    No trigonometry: the ends' directions come from the angle-sum formulas. Rounding moves the box by about
    1e-16 m, which the callers' _EPS_X padding covers."""
    ch = half_cos(tan_half)
    sh = tan_half * ch
    c1, s1 = r_cap * (ca * ch + sa * sh), r_cap * (sa * ch - ca * sh)
    c2, s2 = r_cap * (ca * ch - sa * sh), r_cap * (sa * ch + ca * sh)
    xlo, xhi, ylo, yhi = min(0.0, c1, c2), max(0.0, c1, c2), min(0.0, s1, s2), max(0.0, s1, s2)
    if ca >= ch:
        xhi = r_cap
    if -ca >= ch:
        xlo = -r_cap
    if sa >= ch:
        yhi = r_cap
    if -sa >= ch:
        ylo = -r_cap
    return xlo, xhi, ylo, yhi


@njit(cache=True, inline="always")
def cone_rows(sy, ca, sa, tan_half, half_width, r_cap, y0, res, height):
    """Row range [i0, i1] covering the cone (and its minimum-width strip), clipped to the grid."""
    _, _, ylo, yhi = cone_extent(ca, sa, tan_half, r_cap)
    pad = half_width / max(half_cos(tan_half), 1e-3) + _EPS_X  # the strip's reach, and rounding
    i0 = int(math.ceil((sy + ylo - pad - y0) / res - 0.5))  # the first row whose centre lies in the extent
    i1 = int(math.floor((sy + yhi + pad - y0) / res - 0.5))
    return max(i0, 0), min(i1, height - 1)


@njit(cache=True, inline="always")
def _plane(a, c0, c1):
    """The half-plane a dx <= c0 + c1 dy as bounds on a row at offset dy: a > 0 gives dx <= c0 / a + (c1 / a) dy,
    a < 0 gives dx >= the same, |a| <= _EPS_A leaves a condition on the row alone, c0 + c1 dy >= 0. Returns
    (lower k0, k1, upper k0, k1, condition k0, k1, inexact): the slots a plane does not use hold -+_BIG, which
    never bind; inexact when a is so small (< _A_EXACT) that k0 + k1 dy is not exact to _EPS_X."""
    inexact = _EPS_A < abs(a) < _A_EXACT
    if a > _EPS_A:
        return -_BIG, 0.0, c0 / a, c1 / a, _BIG, 0.0, inexact
    if a < -_EPS_A:
        return c0 / a, c1 / a, _BIG, 0.0, _BIG, 0.0, inexact
    return -_BIG, 0.0, _BIG, 0.0, c0, c1, False


@njit(cache=True, inline="always")
def _half(p, q, r, dy, w):
    """The row interval [lo, hi] of three half-planes (_plane results) and the disk |dx| <= w, whether it is
    empty, and whether a bound is within rounding of a cell (an inexact plane, or a row condition within _EPS_X
    of 0). A row condition rules the row out only below -_EPS_X: the term a dx it drops (|a| <= _EPS_A) can still
    let a cell of a row with a slightly negative value in, and in_cone decides those."""
    lo = max(-w, p[0] + p[1] * dy, q[0] + q[1] * dy, r[0] + r[1] * dy)
    hi = min(w, p[2] + p[3] * dy, q[2] + q[3] * dy, r[2] + r[3] * dy)
    u, v, x = p[4] + p[5] * dy, q[4] + q[5] * dy, r[4] + r[5] * dy
    empty = hi < lo or u < -_EPS_X or v < -_EPS_X or x < -_EPS_X
    unsure = p[6] or q[6] or r[6] or abs(u) < _EPS_X or abs(v) < _EPS_X or abs(x) < _EPS_X
    return lo, hi, empty, unsure


@njit(cache=True, inline="always")
def cone_intervals(spans, i0, i1, sx, sy, ca, sa, t, hw, r_cap, r_free2, x0, y0, res, width):
    """Rows i0..i1 of the cone into spans[i - i0] = (j0, j1, e0, e1, fa, fb): the candidate columns [j0, j1],
    the columns [e0, e1] inside for sure (only the cells of [j0, j1] outside it need the in_cone test: those
    within _EPS_X of a bound, seldom any), and [fa, fb] those also with r^2 < r_free2 for sure (fa > fb: none).

    The cone is the union of the wedge (two edges and along >= 0) and the minimum-width strip (two sides and
    along >= 0), each convex, so each gives an exact row interval; set up once per beam, a row then costs a few
    multiply-adds and a square root. When the two overlap, their hull is the row's exact interval; when they
    do not (rows near the apex of a narrow cone), or a bound is not exact (see _half), every cell of the hull
    is tested. A pass of its own: the rows are independent, so their sqrt chains overlap."""
    w1 = _plane(-sa - t * ca, 0.0, -(ca - t * sa))
    w2 = _plane(sa - t * ca, 0.0, ca + t * sa)
    w3 = _plane(-ca, 0.0, sa)
    s1 = _plane(-sa, hw, -ca)
    s2 = _plane(sa, hw, ca)
    inv = 1.0 / res  # a product, not a quotient, per bound: _EPS_X covers its rounding
    d = _EPS_X * inv
    r_cap2 = r_cap * r_cap
    for i in range(i0, i1 + 1):
        dy = y0 + (i + 0.5) * res - sy
        k = i - i0
        spans[k, 0], spans[k, 1], spans[k, 2], spans[k, 3], spans[k, 4], spans[k, 5] = 0, -1, 0, -1, 0, -1
        rem = r_cap2 - dy * dy
        if rem < 0.0:
            continue
        w = math.sqrt(rem)
        lo, hi, empty, unsure = _half(w1, w2, w3, dy, w)
        lo2, hi2, empty2, unsure2 = _half(s1, s2, w3, dy, w)
        full = unsure or unsure2 or w < _W_EXACT
        if empty:
            if empty2:
                continue
            lo, hi = lo2, hi2
        elif not empty2:
            full = full or lo2 > hi or lo > hi2
            lo, hi = min(lo, lo2), max(hi, hi2)
        f = (sx + lo - x0) * inv - 0.5  # column index whose centre lies on the lower bound
        g = (sx + hi - x0) * inv - 0.5
        if full:  # the wider hull: every cell is tested
            j0 = max(int(math.floor(f)), 0)
            j1 = min(int(math.ceil(g)), width - 1)
            e0, e1 = j1 + 1, j1
        else:
            j0 = max(int(math.ceil(f - d)), 0)
            j1 = min(int(math.floor(g + d)), width - 1)
            e0, e1 = max(int(math.ceil(f + d)), j0), min(int(math.floor(g - d)), j1)
        fa, fb = 0, -1
        rem = r_free2 - dy * dy
        if rem > _W_EXACT * _W_EXACT:
            wf = math.sqrt(rem)
            fa = max(e0, int(math.ceil((sx - wf - x0) * inv - 0.5 + d)))
            fb = min(e1, int(math.floor((sx + wf - x0) * inv - 0.5 - d)))
        spans[k, 0], spans[k, 1], spans[k, 2], spans[k, 3], spans[k, 4], spans[k, 5] = j0, j1, e0, e1, fa, fb


@njit(cache=True, inline="always")
def walk_frame(sx, sy, ca, sa, x0, y0, height, width, tw):
    """Walk a cone along rows, or along columns when it points closer to y than to x: a line of cells costs its
    bounds, and a steep cone has fewer columns than rows. Returns the walk frame (sx, sy, ca, sa, x0, y0, lines,
    cells per line) with x and y swapped for a column walk (exact: every cell test is a sum of products, whose
    terms only swap), and the strides of the tiled layout: a line i starts at (i >> 3) lt + (i & 7) lc, cell j
    of it adds (j >> 3) ct + (j & 7) cc; its tile flags are at (i >> 3) fl + (j >> 3) fc past the cells."""
    t64 = tw << (2 * TILE_SHIFT)
    if abs(sa) > abs(ca):
        return sy, sx, sa, ca, y0, x0, width, height, 1 << (2 * TILE_SHIFT), 1, t64, TILE, 1, tw
    return sx, sy, ca, sa, x0, y0, height, width, t64, TILE, 1 << (2 * TILE_SHIFT), 1, tw, 1


@njit(cache=True, inline="always")
def sensor_pose(pose, c, s, beam):
    """The beam's apex and angle in the map frame; (c, s) = (cos, sin) of the pose's heading."""
    return (pose[0] + c * beam[B_X] - s * beam[B_Y], pose[1] + s * beam[B_X] + c * beam[B_Y],
            pose[2] + beam[B_ANGLE])


@njit(cache=True, inline="always")
def band_half_width(z, beam, params, res):
    """Half-width of the echo's band: band_min, band_k sigma(z), and at least half a cell, so a narrow beam marks
    a cell wherever its reading falls between two cell centres (at 2 cm cells band_min already is half a cell)."""
    return max(params[P_BAND_MIN], params[P_BAND_K] * (beam[B_SIGMA0] + beam[B_K] * z), 0.5 * res)


@njit(cache=True, inline="always")
def occupied_increment(z, tan_half, res, params):
    """l_occ spread over the arc: one of the arc's cells is the echo, so each gets l_occ * min(1, w / arc width),
    w = max(occ_width, res) (at least one int8 step); a beam no wider than a cell keeps the full l_occ."""
    arc = 2.0 * z * tan_half
    w = max(params[P_OCC_WIDTH], res)
    return int(params[P_Q_OCC]) if arc <= w else max(1, int(round(params[P_Q_OCC] * w / arc)))


@njit(cache=True, inline="always")
def flag_base(height, tw):
    """Offset of the tile flags behind the cells (grid.to_tiles): flag of tile (ti, tj) at base + ti tw + tj."""
    return ((height + TILE_MASK) >> TILE_SHIFT) * tw << (2 * TILE_SHIFT)


@njit(cache=True, inline="always")
def _cone_nearest(cells, grid, sx, sy, ca, sa, t, r_cap, q_min, first, cos2):
    """Distance to the nearest cell with q >= q_min in the cone up to r_cap (inf: none), the cells reference.cone_mask
    finds; first: return the first such cell's distance found (any cell will do: _cone_has_occupied); cos2 >= -1:
    only cells whose wall faces the beam (faces, with cos2 = cos(2 face_angle); NO_FACING: any cell).

    Tile by tile over the cone's bounding box: one flag byte per 64 cells says whether a tile can hold one (a
    no-echo cone mostly crosses free space, so most tiles end here); a flagged tile is skipped when its centre
    lies farther than rho (the farthest cell centre from it) from the cone, i.e. outside the cone widened by rho:
    along < -rho, r > r_cap + rho, or |across| beyond both the wedge widened by rho / cos(half) and the strip
    widened by rho. The cells of the remaining tiles nearer than the nearest so far are tested one by one with
    in_cone (and faces)."""
    height, width, tw, x0, y0, res = grid
    hw = 0.5 * res
    r_cap2 = r_cap * r_cap
    best2 = math.inf
    ch = max(half_cos(t), 1e-3)
    xlo, xhi, ylo, yhi = cone_extent(ca, sa, t, r_cap)
    pad = hw / ch + _EPS_X
    inv = 1.0 / res
    i0 = max(int(math.floor((sy + ylo - pad - y0) * inv)), 0)
    i1 = min(int(math.floor((sy + yhi + pad - y0) * inv)), height - 1)
    j0 = max(int(math.floor((sx + xlo - pad - x0) * inv)), 0)
    j1 = min(int(math.floor((sx + xhi + pad - x0) * inv)), width - 1)
    if i1 < i0 or j1 < j0:
        return math.inf
    rho = (TILE - 1) * 0.5 * math.sqrt(2.0) * res * (1.0 + 1e-9) + _EPS_X
    wedge_pad = rho / ch
    r_out2 = (r_cap + rho) * (r_cap + rho)
    fb0 = flag_base(height, tw)
    facing = cos2 >= -1.0
    for ti in range(i0 >> TILE_SHIFT, (i1 >> TILE_SHIFT) + 1):
        cy = y0 + ((ti << TILE_SHIFT) + 0.5 * TILE) * res - sy
        for tj in range(j0 >> TILE_SHIFT, (j1 >> TILE_SHIFT) + 1):
            if cells[fb0 + ti * tw + tj] == 0:
                continue
            cx = x0 + ((tj << TILE_SHIFT) + 0.5 * TILE) * res - sx
            along = cx * ca + cy * sa
            across = abs(cy * ca - cx * sa)
            if along < -rho or cx * cx + cy * cy > r_out2 or (across > along * t + wedge_pad and across > hw + rho):
                continue
            base = ((ti * tw + tj) << (2 * TILE_SHIFT))
            for u in range(TILE * TILE):
                if cells[base + u] >= q_min:
                    i = (ti << TILE_SHIFT) + (u >> TILE_SHIFT)
                    j = (tj << TILE_SHIFT) + (u & TILE_MASK)
                    dx = x0 + (j + 0.5) * res - sx
                    dy = y0 + (i + 0.5) * res - sy
                    r2 = dx * dx + dy * dy
                    if r2 < best2 and in_cone(dx, dy, ca, sa, t, hw, r_cap2) and (
                            not facing or faces(cells, grid, i, j, dx, dy, q_min, cos2)):
                        best2 = r2
                        if first:
                            return math.sqrt(best2)
    return math.sqrt(best2)


@njit(cache=True, inline="always")
def _cone_nearest_sure(cells, grid, sx, sy, ca, sa, t, r_cap, q_min):
    """Distance to the nearest cell with q >= q_min in the cone up to r_cap (inf: none): the sonar model's guard
    against multipath (sensor_model.SensorModel.l_guard), reference.cone_nearest_sure."""
    return _cone_nearest(cells, grid, sx, sy, ca, sa, t, r_cap, q_min, False, NO_FACING)


@njit(cache=True, inline="always")
def tile_index(i, j, tw):
    """Offset of cell (i, j) in a tiled map (grid.to_tiles): its tile's 64 cells, row by row."""
    return (((i >> TILE_SHIFT) * tw + (j >> TILE_SHIFT)) << (2 * TILE_SHIFT)) + ((i & TILE_MASK) << TILE_SHIFT) + \
        (j & TILE_MASK)


@njit(cache=True, inline="always")
def faces(cells, grid, i, j, dx, dy, q_min, cos2):
    """Whether the wall through cell (i, j), (dx, dy) from the sensor, faces the beam (SensorModel.face_angle):
    the principal axis of the cells with q >= q_min within FACE_WINDOW of it is the wall's direction; the ray
    meets the wall within face_angle of its normal when cos(2 incidence) >= cos2. The doubled angles need no
    trigonometry: with the window's moments (integers, n times the covariance) A = n Sxx - Sx^2, C, B likewise,
    the normal's doubled direction is -(A - C, 2B) / L, L = sqrt((A - C)^2 + 4 B^2), the ray's is
    (dx^2 - dy^2, 2 dx dy) / r^2. Fewer than FACE_MIN_CELLS cells, or L < FACE_LINE (A + C) (not a line: a
    corner, a blob): facing every way. reference.faces."""
    height, width, tw = grid[0], grid[1], grid[2]
    n = 0
    sx = 0
    sy = 0
    sxx = 0
    syy = 0
    sxy = 0
    for di in range(-FACE_WINDOW, FACE_WINDOW + 1):
        ii = i + di
        if ii < 0 or ii >= height:
            continue
        for dj in range(-FACE_WINDOW, FACE_WINDOW + 1):
            jj = j + dj
            if jj < 0 or jj >= width:
                continue
            if cells[tile_index(ii, jj, tw)] >= q_min:
                n += 1
                sx += dj
                sy += di
                sxx += dj * dj
                syy += di * di
                sxy += di * dj
    if n < FACE_MIN_CELLS:
        return True
    a = float(n * sxx - sx * sx)
    c = float(n * syy - sy * sy)
    b = float(n * sxy - sx * sy)
    tr = a + c
    ell = math.sqrt((a - c) * (a - c) + 4.0 * b * b)
    if tr <= 0.0 or ell < FACE_LINE * tr:
        return True
    r2 = dx * dx + dy * dy
    return -((a - c) * (dx * dx - dy * dy) + 4.0 * b * dx * dy) >= cos2 * ell * r2


@njit(cache=True, inline="always")
def _cone_nearest_facing(cells, grid, sx, sy, ca, sa, t, r_cap, q_min, cos2):
    """Distance to the nearest cell with q >= q_min in the cone up to r_cap whose wall faces the beam (faces; inf:
    none), on the map before the beam (_cone_nearest with the facing test). reference.cone_nearest_facing."""
    return _cone_nearest(cells, grid, sx, sy, ca, sa, t, r_cap, q_min, False, cos2)


@njit(cache=True, inline="always")
def _cone_has_occupied(cells, grid, sx, sy, ca, sa, t, r_cap):
    """Any cell with q > 0 in the cone up to r_cap, the same cells as reference.cone_mask finds."""
    return _cone_nearest(cells, grid, sx, sy, ca, sa, t, r_cap, 1, True, NO_FACING) < math.inf


@njit(cache=True, inline="always")
def scratch_lines(grid):
    """Lines of cone bounds one beam can need: a cone is walked along rows, or along columns when it points nearer
    to y than to x (walk_frame), so as many as the grid's longer side, not its height."""
    return max(grid.height, grid.width)


@njit(cache=True, inline="always")
def scratch(grid):
    """Scratch for one beam's line bounds (beam_update_into): six integers per line."""
    return np.empty((scratch_lines(grid), 6), dtype=np.int64)


@njit(cache=True)
def beam_update(cells, grid, pose, beam, z, model):
    """beam_update_into with its own scratch (one beam; scan_update reuses one scratch per thread)."""
    return beam_update_into(cells, grid, pose, math.cos(pose[2]), math.sin(pose[2]), beam, z, model, scratch(grid),
                            cells)


@njit(cache=True, inline="always")
def off_axis(dx, dy, ca, sa, t):
    """How far off the beam's axis the cell at (dx, dy) lies, as a share of the cone's half-width at its range:
    0 on the axis, 1 at the edge (capped at 1: the minimum-width strip near the apex)."""
    along = dx * ca + dy * sa
    return min(1.0, abs(dy * ca - dx * sa) / max(along * t, 1e-12))


@njit(cache=True, inline="always")
def nearer(r2, u, best2, best_u):
    """A cell at squared range r2 and off-axis share u replaces the nearest so far (best2, best_u): nearer, or as
    near and closer to the axis (so the order the cells are met in does not matter)."""
    return r2 < best2 or (r2 == best2 and u < best_u)


@njit(cache=True, inline="always")
def _nearest_cells(dx, dy, r2, old, q_sure, ca, sa, t, z_min2, u_min, z_sure2, u_sure):
    """An occupied cell (old > 0) at (dx, dy), r2 from the sensor, into the nearest occupied and the nearest
    confirmed (old >= q_sure) cells so far, each a squared range and an off-axis share (off_axis, nearer)."""
    if r2 <= z_min2 or (old >= q_sure and r2 <= z_sure2):
        ua = off_axis(dx, dy, ca, sa, t)
        if nearer(r2, ua, z_min2, u_min):
            z_min2, u_min = r2, ua
        if old >= q_sure and nearer(r2, ua, z_sure2, u_sure):
            z_sure2, u_sure = r2, ua
    return z_min2, u_min, z_sure2, u_sure


@njit(cache=True)
def beam_update_into(cells, grid, pose, c, s, beam, z, model, spans, ahead):
    """One beam on one particle's map, in one pass over its cone: reads each cell's old value for the likelihood,
    then applies the inverse sonar model. (c, s): cos and sin of the pose's heading, once per particle. spans:
    scratch for the cone's line bounds, at least scratch_lines(grid) rows (checked: a cone walked by columns
    needs one per column). ahead: the next particle's map, whose lines at the same offsets are prefetched
    (memory.py; the map itself when there is no next). Returns (log-likelihood (mode sonar, else 0), sum of squared changes of
    p(m_i), cells changed) -- the last two feed the heuristic weight.

    Likelihood: log p(z | map, pose), the mixture of sensor_model.SensorModel; the same as
    reference.beam_log_likelihood on the map before this beam, followed by reference.beam_map_update."""
    if z < beam[B_MIN]:  # below the beam's minimum range: not a reading, no evidence (NaN compares false)
        return 0.0, 0.0, 0
    height, width, tw, x0, y0, res = grid
    params, prob, mode = model
    sx, sy, ang = sensor_pose(pose, c, s, beam)
    ca = math.cos(ang)
    sa = math.sin(ang)
    t = beam[B_TAN_HALF]
    r_max = beam[B_MAX]
    hw = 0.5 * res
    want_ll = mode == MODE_SONAR
    heuristic = mode == MODE_HEURISTIC
    q_free = int(params[P_Q_FREE])
    q_max = int(params[P_Q_MAX])
    no_echo = math.isnan(z) or z >= r_max
    ll = 0.0
    sigma_e = 1.0
    b = 0.0
    z_face = math.inf
    if no_echo:
        if want_ll:
            hit = _cone_has_occupied(cells, grid, sx, sy, ca, sa, t, r_max)
            ll = params[P_TEMPER] * math.log(params[P_P_NOECHO_OBSTACLE] if hit else params[P_P_NOECHO_CLEAR])
        r_free = min(params[P_NOECHO_FREE_RANGE], r_max)
        r_clear = r_free
        q_occ = 0
        band_lo2 = 1.0
        band_hi2 = -1.0
        r_ll2 = -1.0
        r_cap = r_free
    else:
        sigma = beam[B_SIGMA0] + beam[B_K] * z
        sigma_e = math.sqrt(sigma * sigma + params[P_CELL_VAR] * res * res)
        b = band_half_width(z, beam, params, res)
        r_free = min(z - b, params[P_FREE_RANGE])
        r_clear = min(z - b, params[P_CLEAR_RANGE])
        q_occ = occupied_increment(z, t, res, params)
        q_guard = int(params[P_Q_GUARD])
        if q_guard > 0 and z - b > 0.0:  # a wall seen before the band: the reading may be multipath
            z_guard = _cone_nearest_sure(cells, grid, sx, sy, ca, sa, t, z - b, q_guard)
            if z_guard < z - b:
                r_free = min(r_free, z_guard - b)
                r_clear = min(r_clear, z_guard - b)
                q_occ = 0
        band_lo2 = max(z - b, 0.0) ** 2
        band_hi2 = (z + b) ** 2
        r_ll = min(r_max, z + params[P_CAP_K] * sigma_e)
        r_ll2 = r_ll * r_ll if want_ll else -1.0
        r_cap = max(r_ll, z + b) if want_ll else z + b
        if want_ll and params[P_W_FACE] > 0.0:  # SensorModel.face_angle: on the map before this beam
            z_face = _cone_nearest_facing(cells, grid, sx, sy, ca, sa, t, r_ll, int(params[P_Q_CONFIRMED]),
                                          params[P_FACE_COS2])
    if r_cap <= 0.0:
        return ll, 0.0, 0
    r_free2 = r_free * r_free if r_free > 0.0 else -1.0
    r_clear2 = r_clear * r_clear if r_clear > max(r_free, 0.0) else -1.0  # SensorModel.clear_range
    r_cap2 = r_cap * r_cap
    z_min2 = math.inf  # nearest cell with q > 0
    z_sure2 = math.inf  # nearest confirmed cell, q >= q_sure
    u_min = 1.0  # their off-axis shares (off_axis: SensorModel.w_oblique)
    u_sure = 1.0
    q_sure = int(params[P_Q_CONFIRMED])
    n_band = 0
    n_known = 0
    sq = 0.0
    n = 0
    fb0 = flag_base(height, tw)
    tc = params[P_CARVE_TAN]
    narrow = 0.0 < tc < t  # SensorModel.carve_cone: free space only near the axis, each cell tested
    sx, sy, ca, sa, x0, y0, lines, width, lt, lc, ct, cc, fl, fc = walk_frame(sx, sy, ca, sa, x0, y0, height, width,
                                                                              tw)
    i0, i1 = cone_rows(sy, ca, sa, t, hw, r_cap, y0, res, lines)
    if i1 - i0 + 1 > spans.shape[0]:
        raise ValueError("beam_update_into: scratch spans has fewer rows than the cone has lines")
    cone_intervals(spans, i0, i1, sx, sy, ca, sa, t, hw, r_cap, -1.0 if heuristic or narrow else r_free2, x0, y0,
                   res, width)
    for i in range(i0, i1 + 1):
        dy = y0 + (i + 0.5) * res - sy
        dy2 = dy * dy
        k = i - i0
        j0, j1, e0, e1, fa, fb = spans[k, 0], spans[k, 1], spans[k, 2], spans[k, 3], spans[k, 4], spans[k, 5]
        row = (i >> TILE_SHIFT) * lt + (i & TILE_MASK) * lc
        frow = fb0 + (i >> TILE_SHIFT) * fl
        if j0 <= j1:
            prefetch(ahead, frow + (j0 >> TILE_SHIFT) * fc)
            for tj in range(j0 >> TILE_SHIFT, (j1 >> TILE_SHIFT) + 1):
                prefetch(ahead, row + tj * ct)
        if fb < fa:  # cells [fa, fb] are inside and free for sure: the fast run below
            fa, fb = -1, -2
        j = j0
        while j <= j1:
            if j == fa:  # free space, one cell inside every bound: no tests, r only in flagged tiles
                while j <= fb:
                    tj = j >> TILE_SHIFT
                    base = row + tj * ct
                    u1 = min(fb, j | TILE_MASK) & TILE_MASK
                    if cells[frow + tj * fc] != 0:
                        for u in range(j & TILE_MASK, u1 + 1):
                            old = np.int64(cells[base + u * cc])
                            if old > 0:
                                dx = x0 + ((tj << TILE_SHIFT) + u + 0.5) * res - sx
                                r2 = dx * dx + dy2
                                z_min2, u_min, z_sure2, u_sure = _nearest_cells(dx, dy, r2, old, q_sure, ca, sa, t,
                                                                                z_min2, u_min, z_sure2, u_sure)
                            cells[base + u * cc] = max(old + q_free, -q_max)
                    else:
                        for u in range(j & TILE_MASK, u1 + 1):
                            cells[base + u * cc] = max(np.int64(cells[base + u * cc]) + q_free, -q_max)
                    j = (tj << TILE_SHIFT) + u1 + 1
                continue
            dx = x0 + (j + 0.5) * res - sx
            j += 1
            if (j - 1 < e0 or j - 1 > e1) and not in_cone(dx, dy, ca, sa, t, hw, r_cap2):
                continue
            r2 = dx * dx + dy2
            c = row + ((j - 1) >> TILE_SHIFT) * ct + ((j - 1) & TILE_MASK) * cc
            old = np.int64(cells[c])
            carve = not narrow or abs(dy * ca - dx * sa) <= max((dx * ca + dy * sa) * tc, hw)
            clear = old > 0 and r_free2 <= r2 < r_clear2 and carve
            if (r2 < r_free2 and carve) or clear:
                # the bulk of the cone: free space (past free_range only occupied evidence off), never in the band
                if old > 0:
                    z_min2, u_min, z_sure2, u_sure = _nearest_cells(dx, dy, r2, old, q_sure, ca, sa, t, z_min2, u_min,
                                                                    z_sure2, u_sure)
                new = max(old + q_free, 0 if clear else -q_max)
                cells[c] = new
                if heuristic:
                    d = prob[new + 128] - prob[old + 128]
                    sq += d * d
                    n += 1
                continue
            in_band = band_lo2 <= r2 <= band_hi2
            if r2 <= r_ll2:
                if old > 0:
                    z_min2, u_min, z_sure2, u_sure = _nearest_cells(dx, dy, r2, old, q_sure, ca, sa, t, z_min2, u_min,
                                                                    z_sure2, u_sure)
                if in_band:
                    n_band += 1
                    if old != 0:
                        n_known += 1
            if not in_band:
                continue
            new = min(max(old + q_occ, -q_max), q_max)
            cells[c] = new
            if new > 0:
                cells[frow + ((j - 1) >> TILE_SHIFT) * fc] = 1
            if heuristic:
                d = prob[new + 128] - prob[old + 128]
                sq += d * d
                n += 1
    if want_ll and not no_echo:
        p = range_likelihood(z, math.sqrt(z_min2), n_band, n_known, sigma_e, b, r_max, params, u_min)
        if z_sure2 > z_min2:  # the nearest is tentative: or the echo came from the nearest confirmed cell
            w_t = params[P_W_TENTATIVE]
            p = w_t * p + (1.0 - w_t) * range_likelihood(z, math.sqrt(z_sure2), n_band, n_known, sigma_e, b, r_max,
                                                         params, u_sure)
        w_f = params[P_W_FACE]
        if w_f > 0.0:  # or the echo came from the nearest wall that faces the beam (SensorModel.face_angle)
            p = (1.0 - w_f) * p + w_f * range_likelihood(z, z_face, n_band, n_known, sigma_e, b, r_max, params, 0.0)
        ll = params[P_TEMPER] * math.log(p)
    return ll, sq, n


@njit(cache=True, inline="always")
def range_likelihood(z, z_min, n_band, n_known, sigma_e, b, r_max, params, u_min):
    """p(z | z*) of sensor_model.SensorModel: hit around z*, unexplored band, short return, random reading;
    u_min: z*'s cell off the axis (off_axis), whose direct echo is less likely (w_oblique)."""
    p = params[P_W_RAND] / r_max
    g = 1.0 - params[P_W_OBLIQUE] * u_min * u_min  # the chance that z*'s wall sends a direct echo
    if z_min < math.inf:
        u = (z - z_min) / sigma_e
        p += g * params[P_W_HIT] * math.exp(-0.5 * u * u) / (_SQRT_2PI * sigma_e)
    if z < z_min - b:
        unknown = 1.0 if n_band == 0 else (n_band - n_known) / n_band
        p += params[P_W_NEW] * unknown / (_SQRT_2PI * sigma_e)
    if z < z_min:
        lam = params[P_LAMBDA_SHORT]
        p += params[P_W_SHORT] * lam * math.exp(-lam * z) / (1.0 - math.exp(-lam * z_min))
    elif z > z_min + b:  # a long echo: multipath past a mirror wall, or the mirror gave none (SensorModel.w_long)
        p += (params[P_W_LONG] + (1.0 - g) * params[P_W_HIT]) / max(r_max - z_min, b)
    return p


@njit(cache=True, parallel=True)
def scan_update(maps, grid, poses, beams, ranges, model, loglik):
    """One scan for every particle (parallel over particles), beam by beam: each beam's likelihood on the map as
    the earlier beams of this scan left it, then its map update. mode sonar: loglik = sum of the beams' log p;
    heuristic: the report's log(1 / (1 + MSE of the map change)); map-only: 0."""
    n_p = maps.shape[0]
    mode = model.mode
    n_chunks = min(n_p, SCAN_CHUNKS)  # large chunks, one scratch each
    for ch in prange(n_chunks):
        spans = scratch(grid)
        for p in range(ch * n_p // n_chunks, (ch + 1) * n_p // n_chunks):
            cells = maps[p]
            ahead = maps[p + 1] if p + 1 < n_p else cells
            pose = poses[p]
            c = math.cos(pose[2])
            s = math.sin(pose[2])
            ll = 0.0
            sq = 0.0
            n = 0
            for k in range(beams.shape[0]):
                dl, dq, dn = beam_update_into(cells, grid, pose, c, s, beams[k], ranges[k], model, spans, ahead)
                ll += dl
                sq += dq
                n += dn
            if mode == MODE_HEURISTIC:
                ll = -math.log(1.0 + (sq / n if n > 0 else 0.0))
            loglik[p] = ll


@njit(cache=True, inline="always")
def body_clearance(cells, grid, cx, cy, radius, q_block):
    """Distance from (cx, cy) to the nearest cell centre with q >= q_block within radius (radius when none);
    only tiles whose flag is set are read."""
    height, width, tw, x0, y0, res = grid
    best2 = radius * radius
    i0 = max(int(math.floor((cy - radius - y0) / res - 0.5)), 0)
    i1 = min(int(math.ceil((cy + radius - y0) / res - 0.5)), height - 1)
    j0 = max(int(math.floor((cx - radius - x0) / res - 0.5)), 0)
    j1 = min(int(math.ceil((cx + radius - x0) / res - 0.5)), width - 1)
    fb0 = flag_base(height, tw)
    for i in range(i0, i1 + 1):
        dy = y0 + (i + 0.5) * res - cy
        row = tile_row(i, tw)
        for j in range(j0, j1 + 1):
            if cells[fb0 + (i >> TILE_SHIFT) * tw + (j >> TILE_SHIFT)] == 0:
                continue
            if cells[row + tile_col(j)] >= q_block:
                dx = x0 + (j + 0.5) * res - cx
                best2 = min(best2, dx * dx + dy * dy)
    return math.sqrt(best2)


@njit(cache=True, parallel=True)
def stop_at_walls(maps, grid, before, poses, radius, q_block, step):
    """The map-aware motion model: a particle's body (a disc of `radius`) stops where it would touch a cell of its
    own map with q >= q_block, on the straight path from `before` to `poses`, walked in pieces of `step`; the rule
    of sim.move_with_contact (a piece is refused when it leaves the body closer than radius and closer than the
    piece before, so a body that starts too close may still back off); the heading keeps its new value. Poses are
    changed in place; returns how many particles were stopped."""
    n = poses.shape[0]
    stopped = np.zeros(n, dtype=np.int64)
    for p in prange(n):
        cells = maps[p]
        bx, by = before[p, 0], before[p, 1]
        ex, ey = poses[p, 0], poses[p, 1]
        length = math.hypot(ex - bx, ey - by)
        reach = radius + length
        if body_clearance(cells, grid, bx, by, reach, q_block) >= reach:
            continue  # no blocking cell within radius of any point of the step: most particles end here
        prev = body_clearance(cells, grid, bx, by, radius, q_block)
        k = max(1, int(math.ceil(length / step)))
        for s in range(1, k + 1):
            f = s / k
            gap = body_clearance(cells, grid, bx + f * (ex - bx), by + f * (ey - by), radius, q_block)
            if gap < radius and gap < prev:
                g = (s - 1) / k
                poses[p, 0] = bx + g * (ex - bx)
                poses[p, 1] = by + g * (ey - by)
                stopped[p] = 1
                break
            prev = gap
    return stopped.sum()


@njit(cache=True)
def normalise_log_weights(logw):
    """Weights w_i = exp(l_i - max) / sum: exact in log space."""
    m = -math.inf
    for v in logw:
        m = max(m, v)
    w = np.empty_like(logw)
    s = 0.0
    for i in range(logw.shape[0]):
        w[i] = math.exp(logw[i] - m)
        s += w[i]
    for i in range(logw.shape[0]):
        w[i] /= s
    return w


@njit(cache=True)
def effective_sample_size(w):
    """Normalised effective sample size 1 / (N sum w_i^2) of normalised weights, in [1/N, 1]."""
    s = 0.0
    for v in w:
        s += v * v
    return 1.0 / (w.shape[0] * s)


@njit(cache=True)
def systematic_resample(w, u0):
    """Low-variance resampling (Thrun et al., Probabilistic Robotics, table 4.4): one uniform u0 in [0, 1),
    pointers (u0 + k) / N through the cumulative weights. Returns sorted ancestor indices."""
    n = w.shape[0]
    idx = np.empty(n, dtype=np.int64)
    c = w[0]
    i = 0
    for k in range(n):
        u = (u0 + k) / n
        while u > c and i < n - 1:
            i += 1
            c += w[i]
        idx[k] = i
    return idx


@njit(cache=True)
def plan_copies(idx):
    """In-place resampling plan: every drawn particle keeps its own slot; its extra copies go into the slots of
    particles not drawn. Returns parent (parent[k] = slot k's source) and the (src, dst) pairs to copy."""
    n = idx.shape[0]
    count = np.zeros(n, dtype=np.int64)
    for k in range(n):
        count[idx[k]] += 1
    parent = np.arange(n)
    free = np.empty(n, dtype=np.int64)
    n_free = 0
    for k in range(n):
        if count[k] == 0:
            free[n_free] = k
            n_free += 1
    src = np.empty(n_free, dtype=np.int64)
    dst = np.empty(n_free, dtype=np.int64)
    f = 0
    for k in range(n):
        for _ in range(count[k] - 1):
            src[f] = k
            dst[f] = free[f]
            parent[free[f]] = k
            f += 1
    return parent, src, dst


@njit(cache=True, parallel=True)
def copy_maps(maps, src, dst):
    """maps[dst[k]] = maps[src[k]]; sources are never destinations (plan_copies), so this is safe in parallel.
    Rows on whole cache lines (grid.zeros_maps) are copied with streaming stores (memory.stream_copy)."""
    streaming = maps.shape[1] % 64 == 0 and maps.ctypes.data % 64 == 0
    for k in prange(src.shape[0]):
        if streaming:
            stream_copy(maps[dst[k]], maps[src[k]])
        else:
            maps[dst[k]] = maps[src[k]]


@njit(cache=True, parallel=True)
def grow_maps(old, old_grid, new, new_grid, di, dj):
    """Copy tiled maps into a grid larger by whole tiles: old tile (ti, tj) becomes new tile (ti + di, tj + dj),
    its 64 cells and its flag; new must be zeroed (unknown cells, flags 0). grid.from_tiles / to_tiles with a pad
    between them is the reference (FastSLAM's reference backend keeps plain grids and pads them)."""
    oth = (old_grid.height + TILE_MASK) >> TILE_SHIFT
    otw, ntw = old_grid.tw, new_grid.tw
    ofb, nfb = flag_base(old_grid.height, otw), flag_base(new_grid.height, ntw)
    n64 = TILE * TILE
    for p in prange(old.shape[0]):
        for ti in range(oth):
            for tj in range(otw):
                a = (ti * otw + tj) * n64
                b = ((ti + di) * ntw + tj + dj) * n64
                new[p, b:b + n64] = old[p, a:a + n64]
                new[p, nfb + (ti + di) * ntw + tj + dj] = old[p, ofb + ti * otw + tj]

