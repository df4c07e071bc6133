"""The mean end points in copy-on-write tiles (slam/end_points.py) against plain grids: every operation the filter
does (a scan's update, resampling's copies, a grown grid) gives the plain grids' values bit for bit, tiles are
shared until written and freed when no particle points at them, and the laser filter runs the same in both
layouts."""
import math
from types import SimpleNamespace as NS

import numpy as np

from isas_crawler.slam import FastSLAM, GridSpec, Sensor, SensorModel
from isas_crawler.slam import end_points as E
from isas_crawler.slam import kernels as K
from isas_crawler.slam import reference as R
from isas_crawler.slam.beams import beam_array
from isas_crawler.slam.grid import TILE
from test_slam_proposal import scan_of

GRID = GridSpec.from_extent(-1.03, -0.51, 3.2, 2.1, 0.05)  # 53 x 85 cells: partial tiles on both sides


def check_counts(e):
    """refs[s] is the number of table entries pointing at slot s; the free stack holds exactly the others."""
    counts = np.bincount(e.table.ravel(), minlength=len(e.pool))
    counts[0] = 0
    assert np.array_equal(counts, e.refs)
    free = e.free[:e.state[0]]
    assert len(set(free.tolist())) == len(free) and 0 not in free
    assert set(free.tolist()) == set(np.flatnonzero(counts == 0).tolist()) - {0}


def test_a_copy_shares_its_source_tiles_until_it_writes_them():
    rng = np.random.default_rng(0)
    g = GRID.geometry
    ends = rng.uniform(-1.0, 2.0, (60, 4))
    e = E.EndPoints(4, *GRID.shape, capacity=2)  # the pool grows as the scans need
    e.update(g, rng.normal(0, 0.2, (4, 3)), ends)
    check_counts(e)
    held = e.tiles_used
    before = e.dense()
    e.share([0, 0], [2, 3])  # particles 2 and 3 become copies of 0: no tile copied, theirs freed
    check_counts(e)
    after = e.dense()
    assert np.array_equal(after[2], before[0]) and np.array_equal(after[3], before[0])
    assert e.tiles_used < held and (e.table[2] == e.table[0]).all()
    shared = e.tiles_used
    poses = np.zeros((4, 3))
    poses[:3, 0] = 100.0  # particles 0-2's end point falls off the grid: only particle 3 writes
    one = np.array([[0.31, 0.42, 0.31, 0.42]])  # one end point: particle 3 copies that one tile, no other
    e.update(g, poses, one)
    check_counts(e)
    assert e.tiles_used == shared + 1
    dense = after.copy()
    E.hit_update(dense, g, poses, one)
    assert np.array_equal(e.dense(), dense)
    assert np.array_equal(e.dense()[0], before[0])  # the source untouched
    e.share([1, 1, 1], [0, 2, 3])  # every copy of 0 overwritten: its tiles all freed
    check_counts(e)
    assert (e.table == e.table[1]).all() and e.tiles_used == np.count_nonzero(e.table[1])


def test_tiles_equal_plain_grids_through_updates_resampling_and_growth():
    """A random sequence of what the filter does, on the tiles and on plain grids (the dense kernel, itself equal
    to reference.hit_update): equal after every step, the counts consistent."""
    rng = np.random.default_rng(5)
    n = 6
    grid = GRID
    e = E.EndPoints(n, *grid.shape, capacity=4)
    dense = np.zeros((n,) + grid.shape + (3,), dtype=np.int16)
    for step in range(40):
        op = step % 4
        if op in (0, 1):
            poses = np.column_stack([rng.normal(1.0, 0.5, n), rng.normal(0.8, 0.5, n), rng.uniform(-3, 3, n)])
            ends = rng.uniform(-1.5, 1.5, (rng.integers(1, 80), 4))
            e.update(grid.geometry, poses, ends)
            if step < 8:
                r = dense.copy()
                R.hit_update(r, grid.geometry, poses, ends)
            E.hit_update(dense, grid.geometry, poses, ends)
            if step < 8:
                assert np.array_equal(r, dense)
        elif op == 2:
            w = rng.dirichlet(np.ones(n) * 0.3)
            _, src, dst = K.plan_copies(K.systematic_resample(w, float(rng.random())))
            e.share(src, dst)
            K.copy_maps(dense.reshape(n, -1).view(np.int8), src, dst)
        elif step % 8 == 3:  # grow by whole tiles on the left and below (keeping every cell in the world)
            di, dj = int(rng.integers(0, 3)), int(rng.integers(0, 3))
            th, tw = grid.tiles
            new = GridSpec(grid.x0 - dj * TILE * grid.res, grid.y0 - di * TILE * grid.res, grid.res,
                           (th + di + 1) * TILE, (tw + dj + 2) * TILE, grow=True)
            e.grow(new.height, new.width, di, dj)
            d = np.zeros((n,) + new.shape + (3,), dtype=np.int16)
            d[:, di * TILE:di * TILE + grid.height, dj * TILE:dj * TILE + grid.width] = dense
            dense, grid = d, new
        assert np.array_equal(e.dense(), dense), step
        check_counts(e)
    assert e.tiles_used * E.TILE_BYTES < dense[0].nbytes * n / 4  # sparse: far fewer bytes than the plain grids


def test_the_laser_filter_is_the_same_with_tiles_and_with_plain_grids():
    """GMapping's loop over a walk through a room, growing its grid and resampling: poses, weights, maps and mean
    end points equal bit for bit between the two layouts."""
    beams = [NS(x=0.1, y=0.0, angle=a, cone=math.radians(0.5), max_range=8.0, sigma0=0.01, k=0.0)
             for a in np.linspace(-math.pi, math.pi, 90, endpoint=False)]
    b = beam_array(beams)
    start = np.array([1.0, 1.0, 0.3])
    runs = []
    for layout in ("tiles", "dense"):
        s = FastSLAM(12, sensor=Sensor(beams, model=SensorModel.laser()), start=start, seed=3, end_points=layout)
        rng = np.random.default_rng(4)
        truth = start.copy()
        s.update(scan_of(truth, b, rng))
        for k in range(8):
            step = np.array([0.4, 0.0, 0.25 if k % 3 == 2 else 0.0])
            c, sn = math.cos(truth[2]), math.sin(truth[2])
            truth = truth + [c * step[0], sn * step[0], step[2]]
            s.step((step + [0.03, -0.02, 0.02], np.diag([0.06, 0.06, 0.06]) ** 2), scan_of(truth, b, rng))
        runs.append(s)
    a, d = runs
    assert a.n_grown >= 1 and a.n_resamples >= 1 and a.n_matched > 0
    assert isinstance(a.hits, E.EndPoints) and isinstance(d.hits, np.ndarray)
    assert np.array_equal(a.poses, d.poses) and np.array_equal(a.log_weights, d.log_weights)
    assert np.array_equal(a.maps, d.maps) and np.array_equal(a.mean_end_points(), d.hits)
    assert np.array_equal(a.best_path, d.best_path)
    assert a.bytes_per_particle < d.bytes_per_particle - 0.8 * d.hits[0].nbytes
