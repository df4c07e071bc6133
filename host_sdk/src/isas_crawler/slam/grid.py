"""Occupancy grid geometry and log-odds quantisation.

Cells hold saturating int8 log-odds: q * LOG_ODDS_STEP is the log-odds l(m_i), 0 is the prior (never seen).
int8 keeps a 4 m x 4 m map at 2 cm to 40.6 kB per particle (cells, tile flags and padding to a whole cache line), so
10,000 particles fit in 406 MB.
Row i, column j is the cell whose centre is (x0 + (j + 0.5) res, y0 + (i + 0.5) res) in the map frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

LOG_ODDS_STEP = 0.05  # log-odds per int8 unit
Q_MAX = 127  # saturation: |l| <= 6.35, p in [0.0017, 0.9983]

UNKNOWN, FREE, OCCUPIED = -1, 0, 1
TILE_SHIFT = 3  # maps are stored in 8 x 8 tiles of 64 bytes, one cache line each
TILE = 1 << TILE_SHIFT
TILE_MASK = TILE - 1
LINE = 64  # bytes per cache line: a map row is padded to whole lines and starts on one, so a tile is one line


def to_tiles(q: np.ndarray) -> np.ndarray:
    """(..., H, W) grids to the kernels' layout (..., map_bytes(H, W)): the cells in 8 x 8 tiles (padded with
    unknown cells), then one flag byte per tile, 1 when the tile may hold an occupied cell (q > 0), then zeros up
    to a whole cache line."""
    h, w = q.shape[-2:]
    th, tw = -(-h // TILE), -(-w // TILE)
    pad = [(0, 0)] * (q.ndim - 2) + [(0, th * TILE - h), (0, tw * TILE - w)]
    p = np.moveaxis(np.pad(q, pad).reshape(q.shape[:-2] + (th, TILE, tw, TILE)), -3, -2)
    flags = (p > 0).any(axis=(-2, -1)).astype(np.int8).reshape(q.shape[:-2] + (th * tw,))
    cells = np.ascontiguousarray(p).reshape(q.shape[:-2] + (th * tw * TILE * TILE,))
    pad = np.zeros(q.shape[:-2] + (map_bytes(h, w) - th * tw * (TILE * TILE + 1),), dtype=np.int8)
    return np.concatenate([cells, flags, pad], axis=-1)


def map_bytes(height: int, width: int) -> int:
    """Bytes of one tiled map: the 64-byte tiles, a flag byte per tile, padded to a whole cache line."""
    n = -(-height // TILE) * -(-width // TILE)
    return -(-n * (TILE * TILE + 1) // LINE) * LINE


def zeros_maps(n: int, height: int, width: int) -> np.ndarray:
    """(n, map_bytes) zeroed int8 maps whose rows start on cache lines (numpy itself aligns to 16 bytes only):
    a tile then costs one cache miss, not two."""
    return zeros_aligned((n, map_bytes(height, width)), np.int8)


def zeros_aligned(shape, dtype) -> np.ndarray:
    """A zeroed C-contiguous array that starts on a cache line (numpy itself aligns to 16 bytes only), so that its
    rows, when they are whole lines, can be copied with streaming stores (kernels.copy_maps)."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape)) * dtype.itemsize
    raw = np.zeros(n + LINE, dtype=np.int8)
    off = -raw.ctypes.data % LINE
    return raw[off:off + n].view(dtype).reshape(shape)


def tile_flags(t: np.ndarray, height: int, width: int) -> np.ndarray:
    """The flag bytes of tiled maps, (..., TH, TW)."""
    th, tw = -(-height // TILE), -(-width // TILE)
    return t[..., th * tw * TILE * TILE:th * tw * (TILE * TILE + 1)].reshape(t.shape[:-1] + (th, tw))


def from_tiles(t: np.ndarray, height: int, width: int) -> np.ndarray:
    """The tiled layout back to (..., height, width) grids (the flags dropped)."""
    th, tw = -(-height // TILE), -(-width // TILE)
    p = t[..., :th * tw * TILE * TILE].reshape(t.shape[:-1] + (th, tw, TILE, TILE))
    return np.moveaxis(p, -2, -3).reshape(t.shape[:-1] + (th * TILE, tw * TILE))[..., :height, :width]


def q_to_probability() -> np.ndarray:
    """Table p(m_i) for every int8 value, indexed by q + 128."""
    q = np.arange(-128, 128, dtype=np.float64)
    return 1.0 / (1.0 + np.exp(-q * LOG_ODDS_STEP))


def log_odds_to_q(l: float) -> int:
    """Nearest int8 step of a log-odds increment (at least one step if l != 0)."""
    q = int(round(l / LOG_ODDS_STEP))
    if q == 0 and l != 0.0:
        q = 1 if l > 0 else -1
    return max(-Q_MAX, min(Q_MAX, q))


class GridGeometry(NamedTuple):
    """What a kernel needs to know of a grid (GridSpec.geometry): cells (height rows, width columns), tiles per
    tile row tw, the lower-left corner (x0, y0) and the cell size res. One record passed to numba as a tuple."""

    height: int
    width: int
    tw: int
    x0: float
    y0: float
    res: float


@dataclass(frozen=True)
class GridSpec:
    """Extent of the map: lower-left corner (x0, y0), cell size res, shape (height, width). grow: the filter
    enlarges the grid (by whole tiles, keeping every cell where it is in the world) when a scan reaches past it;
    otherwise what lies outside is not mapped."""

    x0: float
    y0: float
    res: float
    height: int
    width: int
    grow: bool = False

    @classmethod
    def around(cls, x: float, y: float, size: float = 4.0, res: float = 0.02, grow: bool = False) -> "GridSpec":
        """A square map of side `size` metres centred on (x, y)."""
        if res <= 0 or size <= res:
            raise ValueError(f"grid needs 0 < res < size, got res={res}, size={size}")
        n = int(np.ceil(size / res))
        return cls(x - n * res / 2, y - n * res / 2, res, n, n, grow)

    @classmethod
    def from_extent(cls, xmin: float, ymin: float, xmax: float, ymax: float, res: float = 0.02,
                    grow: bool = False) -> "GridSpec":
        if res <= 0 or xmax - xmin <= res or ymax - ymin <= res:
            raise ValueError(f"bad grid extent ({xmin}, {ymin}, {xmax}, {ymax}) at res {res}")
        return cls(xmin, ymin, res, int(np.ceil((ymax - ymin) / res)), int(np.ceil((xmax - xmin) / res)), grow)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) as matplotlib's imshow wants it."""
        return (self.x0, self.x0 + self.width * self.res, self.y0, self.y0 + self.height * self.res)

    @property
    def geometry(self) -> GridGeometry:
        """The kernels' record of this grid (ints and floats exactly, so numba compiles one signature)."""
        return GridGeometry(int(self.height), int(self.width), int(self.tiles[1]), float(self.x0), float(self.y0),
                            float(self.res))

    @property
    def tiles(self) -> tuple[int, int]:
        return (-(-self.height // TILE), -(-self.width // TILE))

    @property
    def bytes_per_map(self) -> int:
        return map_bytes(self.height, self.width)  # int8 cells in whole tiles, a flag byte per tile, line padding

    def world_to_cell(self, x, y):
        """(row, col) integer indices of the cells holding world points (may lie outside the grid)."""
        col = np.floor((np.asarray(x, dtype=np.float64) - self.x0) / self.res).astype(np.int64)
        row = np.floor((np.asarray(y, dtype=np.float64) - self.y0) / self.res).astype(np.int64)
        return row, col

    def cell_to_world(self, row, col):
        """World (x, y) of cell centres."""
        x = self.x0 + (np.asarray(col, dtype=np.float64) + 0.5) * self.res
        y = self.y0 + (np.asarray(row, dtype=np.float64) + 0.5) * self.res
        return x, y

    def contains(self, row, col):
        row, col = np.asarray(row), np.asarray(col)
        return (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)


def ml_map(q: np.ndarray) -> np.ndarray:
    """Maximum-likelihood map of one log-odds grid: -1 unknown (q == 0), 0 free, 1 occupied."""
    out = np.full(q.shape, UNKNOWN, dtype=np.int8)
    out[q < 0] = FREE
    out[q > 0] = OCCUPIED
    return out
