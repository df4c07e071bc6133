"""Every particle's mean end points (GMapping's loop, proposal.gm_*) in copy-on-write tiles, as numba kernels; the
obvious version (plain (N, H, W, 3) grids) is in reference.py.

A cell's mean end point is three int16: the x and y offsets of the mean of the laser end points that fell in it,
from the cell's centre in units of res / HIT_SCALE, and their count (capped at HIT_CAP). Only
cells on walls ever hold one, so storing them for every cell of every particle (6 bytes a cell: 29 MB a particle
on the Intel log's final grid) wastes nearly all of it. Here they live in 8 x 8 tiles (the log-odds maps' tiles,
grid.TILE) of 384 bytes in one pool shared by all particles:

  table (N, T) int32   particle p's tile t (row-major over the grid's TH x TW tiles) is pool[table[p, t]];
                       slot 0 is the zero tile (no end points), shared by every tile never written;
  pool (C, 64, 3)      the tiles, cell (i, j) of a tile at ((i & 7) << 3) + (j & 7);
  refs (C,) int32      how many table entries point at each slot (slot 0: not counted);
  free (C,) int32      a stack of the slots no table entry points at, state[0] of them.

A write into a tile that another particle also points at (refs > 1) first copies it (copy on write, FastSLAM's
map sharing, Montemerlo et al. 2002); a write into the zero tile takes a fresh slot. Resampling (share) points a
copy's table at its source's tiles and copies nothing: a particle costs its table (4 bytes a tile) plus the
tiles it alone holds. The values are those of the dense grid bit for bit (the same arithmetic, cell by cell).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from .grid import TILE, TILE_MASK, TILE_SHIFT

HIT_SCALE = 16384.0  # a cell's mean end point: int16 offsets from its centre in units of res / HIT_SCALE
HIT_CAP = 255  # the mean is over a cell's hits, the last about HIT_CAP of them once it has more
CELLS = TILE * TILE  # cells per tile
TILE_BYTES = CELLS * 3 * 2  # one tile of the pool


# The kernels below and proposal.gm_* take either layout: the tiles, as the tuples EndPoints.arrays (all particles:
# table, pool, refs, free, state) and EndPoints.of (one particle: table row, pool), or plain int16 grids, (N, H, W, 3)
# and (H, W, 3) (FastSLAM's end_points="dense", the layout before the tiles, for tests and benchmarks). numba
# compiles each kernel once per layout; these helpers are the only code that differs.

def hit_at(hits, grid, i, j, c):
    """Component c (0: x offset, 1: y offset, 2: count) of cell (i, j)'s mean end point in one particle's hits,
    (i, j) inside the grid."""
    if isinstance(hits, np.ndarray):
        return hits[i, j, c]
    row, pool = hits
    return pool[row[(i >> TILE_SHIFT) * grid.tw + (j >> TILE_SHIFT)], ((i & TILE_MASK) << TILE_SHIFT) + (j & TILE_MASK),
                c]


@overload(hit_at, inline="always")
def _hit_at(hits, grid, i, j, c):
    if isinstance(hits, types.Array):
        return lambda hits, grid, i, j, c: hits[i, j, c]

    def tiled(hits, grid, i, j, c):
        row, pool = hits
        return pool[row[(i >> TILE_SHIFT) * grid.tw + (j >> TILE_SHIFT)],
                    ((i & TILE_MASK) << TILE_SHIFT) + (j & TILE_MASK), c]
    return tiled


def particle(hits, p):
    """Particle p's hits out of all particles' (the layouts above)."""
    if isinstance(hits, np.ndarray):
        return hits[p]
    return (hits[0][p], hits[1])


@overload(particle, inline="always")
def _particle(hits, p):
    if isinstance(hits, types.Array):
        return lambda hits, p: hits[p]
    return lambda hits, p: (hits[0][p], hits[1])


def n_maps(hits):
    return hits.shape[0] if isinstance(hits, np.ndarray) else hits[0].shape[0]


@overload(n_maps, inline="always")
def _n_maps(hits):
    if isinstance(hits, types.Array):
        return lambda hits: hits.shape[0]
    return lambda hits: hits[0].shape[0]


@njit(cache=True, inline="always")
def _take(free, state):
    state[0] -= 1
    return free[state[0]]


@njit(cache=True, inline="always")
def _release(slot, refs, free, state):
    refs[slot] -= 1
    if refs[slot] == 0:
        free[state[0]] = slot
        state[0] += 1


@njit(cache=True, inline="always")
def _own(table, pool, refs, free, state, p, t):
    """The slot of particle p's tile t, made its own to write: a fresh zeroed slot for the zero tile, a copy for
    a shared one (the caller has reserved enough free slots)."""
    s = table[p, t]
    if s == 0:
        n = _take(free, state)
        pool[n] = 0
        refs[n] = 1
        table[p, t] = n
        return n
    if refs[s] > 1:
        n = _take(free, state)
        pool[n] = pool[s]
        refs[n] = 1
        refs[s] -= 1
        table[p, t] = n
        return n
    return s


def writable(hits, grid, p, i, j):
    """Cell (i, j) of particle p's mean end points as a writable (3,) view (a tile made p's own first)."""
    if isinstance(hits, np.ndarray):
        return hits[p, i, j]
    table, pool, refs, free, state = hits
    t = (i >> TILE_SHIFT) * grid.tw + (j >> TILE_SHIFT)
    s = table[p, t]
    if s == 0 or refs[s] > 1:
        n = free[state[0] - 1]
        state[0] -= 1
        pool[n] = pool[s]
        refs[n] = 1
        if s:
            refs[s] -= 1
        table[p, t] = n
        s = n
    return pool[s, ((i & TILE_MASK) << TILE_SHIFT) + (j & TILE_MASK)]


@overload(writable, inline="always")
def _writable(hits, grid, p, i, j):
    if isinstance(hits, types.Array):
        return lambda hits, grid, p, i, j: hits[p, i, j]

    def tiled(hits, grid, p, i, j):
        table, pool, refs, free, state = hits
        slot = _own(table, pool, refs, free, state, p, (i >> TILE_SHIFT) * grid.tw + (j >> TILE_SHIFT))
        return pool[slot, ((i & TILE_MASK) << TILE_SHIFT) + (j & TILE_MASK)]
    return tiled


@njit(cache=True)
def hit_update(hits, grid, poses, ends):
    """Every particle's mean end points after a scan from its pose: the cell holding each end point moves its mean
    by (end - mean) / n, n its hits so far (capped at HIT_CAP), rounded to the int16 unit. One particle after the
    other (the tiles' free stack is shared); the tiles need ends.shape[0] * N free slots at most
    (EndPoints.update reserves them)."""
    unit = grid.res / HIT_SCALE
    inv = 1.0 / grid.res
    for p in range(n_maps(hits)):
        c, s = math.cos(poses[p, 2]), math.sin(poses[p, 2])
        for b in range(ends.shape[0]):
            ex = poses[p, 0] + c * ends[b, 0] - s * ends[b, 1]
            ey = poses[p, 1] + s * ends[b, 0] + c * ends[b, 1]
            i = int(math.floor((ey - grid.y0) * inv))
            j = int(math.floor((ex - grid.x0) * inv))
            if i < 0 or j < 0 or i >= grid.height or j >= grid.width:
                continue
            h = writable(hits, grid, p, i, j)
            n = min(int(h[2]) + 1, HIT_CAP)
            ox = (ex - grid.x0 - (j + 0.5) * grid.res) / unit
            oy = (ey - grid.y0 - (i + 0.5) * grid.res) / unit
            h[0] = int(round(h[0] + (ox - h[0]) / n))
            h[1] = int(round(h[1] + (oy - h[1]) / n))
            h[2] = n


@njit(cache=True)
def share(table, refs, free, state, src, dst):
    """Resampling: particle dst[k] becomes a copy of src[k] by pointing at its tiles (sources are never
    destinations, fastslam's plan_copies); the tiles dst[k] alone held go back to the free stack."""
    for k in range(src.shape[0]):
        a_row, b_row = table[src[k]], table[dst[k]]
        for t in range(a_row.shape[0]):
            a, b = a_row[t], b_row[t]
            if a == b:
                continue
            if a:
                refs[a] += 1
            if b:
                _release(b, refs, free, state)
            b_row[t] = a


@njit(cache=True)
def to_dense(table, pool, height, width, tw, out):
    """out (N, height, width, 3) int16: the plain grids (reference.py's layout)."""
    for p in range(table.shape[0]):
        for i in range(height):
            for j in range(width):
                s = table[p, (i >> TILE_SHIFT) * tw + (j >> TILE_SHIFT)]
                if s:
                    out[p, i, j] = pool[s, ((i & TILE_MASK) << TILE_SHIFT) + (j & TILE_MASK)]


class EndPoints:
    """The mean end points of n maps of height x width cells (the layout above). of(p): particle p's, as the
    gm kernels read them; update: a scan's end points from the particles' poses; share: resampling's copies;
    grow: a grid grown by whole tiles; dense / from_dense: the plain grids."""

    def __init__(self, n: int, height: int, width: int, capacity: int = 1024):
        self.n, self.height, self.width = int(n), int(height), int(width)
        self.th, self.tw = -(-self.height // TILE), -(-self.width // TILE)
        self.table = np.zeros((self.n, self.th * self.tw), dtype=np.int32)
        capacity = max(int(capacity), 2)
        self.pool = np.zeros((capacity, CELLS, 3), dtype=np.int16)
        self.refs = np.zeros(capacity, dtype=np.int32)
        self.free = np.zeros(capacity, dtype=np.int32)
        self.free[:capacity - 1] = np.arange(capacity - 1, 0, -1)  # slot 1 on top
        self.state = np.array([capacity - 1], dtype=np.int64)

    def of(self, p: int):
        return (self.table[p], self.pool)

    @property
    def arrays(self):
        """(table, pool, refs, free, state): what gm_match and hit_update take."""
        return (self.table, self.pool, self.refs, self.free, self.state)

    @property
    def tiles_used(self) -> int:
        """Slots holding a tile (the zero tile not counted): what the pool must keep."""
        return len(self.pool) - 1 - int(self.state[0])

    @property
    def nbytes(self) -> int:
        """Bytes in use: every table, and the tiles held (each once, however many particles share it)."""
        return self.table.nbytes + self.tiles_used * TILE_BYTES

    def reserve(self, k: int) -> None:
        """At least k free slots (the pool doubles, or grows to fit, when it has fewer)."""
        n_free = int(self.state[0])
        if n_free >= k:
            return
        old = len(self.pool)
        new = max(2 * old, old + k - n_free)
        pool = np.zeros((new, CELLS, 3), dtype=np.int16)
        pool[:old] = self.pool
        refs = np.zeros(new, dtype=np.int32)
        refs[:old] = self.refs
        free = np.zeros(new, dtype=np.int32)
        free[:n_free] = self.free[:n_free]
        free[n_free:n_free + new - old] = np.arange(new - 1, old - 1, -1)
        self.pool, self.refs, self.free = pool, refs, free
        self.state[0] = n_free + new - old

    def update(self, grid, poses, ends) -> None:
        """hit_update over a grid.GridGeometry of this store's shape."""
        self.reserve(self.n * len(ends))
        hit_update(self.arrays, grid, poses, ends)

    def share(self, src, dst) -> None:
        share(self.table, self.refs, self.free, self.state, np.asarray(src, np.int64), np.asarray(dst, np.int64))

    def grow(self, height: int, width: int, di: int, dj: int) -> None:
        """A grid of height x width cells, larger by whole tiles: old tile (ti, tj) becomes (ti + di, tj + dj)."""
        th, tw = -(-int(height) // TILE), -(-int(width) // TILE)
        table = np.zeros((self.n, th * tw), dtype=np.int32)
        table.reshape(self.n, th, tw)[:, di:di + self.th, dj:dj + self.tw] = self.table.reshape(self.n, self.th,
                                                                                             self.tw)
        self.table, self.height, self.width, self.th, self.tw = table, int(height), int(width), th, tw

    def dense(self) -> np.ndarray:
        """(N, H, W, 3) int16: the plain grids."""
        out = np.zeros((self.n, self.height, self.width, 3), dtype=np.int16)
        to_dense(self.table, self.pool, self.height, self.width, self.tw, out)
        return out

    @classmethod
    def from_dense(cls, hits) -> "EndPoints":
        """A store holding the plain grids hits (N, H, W, 3): each tile with a nonzero value in a slot of its own."""
        hits = np.asarray(hits, dtype=np.int16)
        n, h, w = hits.shape[:3]
        e = cls(n, h, w)
        padded = np.zeros((n, e.th * TILE, e.tw * TILE, 3), dtype=np.int16)
        padded[:, :h, :w] = hits
        tiles = padded.reshape(n, e.th, TILE, e.tw, TILE, 3).transpose(0, 1, 3, 2, 4, 5).reshape(n, e.th * e.tw,
                                                                                                CELLS, 3)
        held = np.argwhere(tiles.any(axis=(2, 3)))
        e.reserve(len(held))
        for p, t in held:
            s = e.free[e.state[0] - 1]
            e.state[0] -= 1
            e.pool[s] = tiles[p, t]
            e.refs[s] = 1
            e.table[p, t] = s
        return e
