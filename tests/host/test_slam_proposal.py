"""The scan-matching proposal (slam/proposal.py): each kernel against its reference, a synthetic laser scan of a known
room matched within a cell from a guess 10 cm and 5 degrees off, and the filter using it by default for dense
scans only."""
import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from isas_crawler.slam import FastSLAM, GridSpec, Sensor, SensorModel
from isas_crawler.slam import end_points as E
from isas_crawler.slam import proposal as P
from isas_crawler.slam import reference as R
from isas_crawler.slam.beams import beam_array
from isas_crawler.slam.fastslam import GROW_MARGIN, _inverse, cholesky_psd
from isas_crawler.slam.grid import TILE, to_tiles
from test_slam_laser import ROOM, cast

RES = 0.05
GRID = GridSpec.from_extent(-0.5123, -0.4871, 8.5, 6.5, RES)  # walls off the cell borders
NOISE = NS(sigma0=0.01, k=0.0)


def laser(n=180, max_range=8.0):
    return beam_array([NS(x=0.1, y=0.0, angle=a, cone=math.radians(0.5), max_range=max_range)
                       for a in np.linspace(-math.pi, math.pi, n, endpoint=False)], NOISE)


def room_map(thickness=0.5 * RES):
    """The room as a laser would leave it: walls occupied (q 60), the space inside free (q -40), outside unknown."""
    rows, cols = np.indices(GRID.shape)
    x, y = GRID.cell_to_world(rows, cols)
    q = np.zeros(GRID.shape, dtype=np.int8)
    q[(x > 0) & (x < 8) & (y > 0) & (y < 6)] = -40
    for (ax, ay), (bx, by) in ROOM:
        d = np.array([bx - ax, by - ay])
        t = np.clip(((x - ax) * d[0] + (y - ay) * d[1]) / (d @ d), 0, 1)
        q[np.hypot(x - ax - t * d[0], y - ay - t * d[1]) < thickness] = 60
    return q


def scan_of(pose, beams, rng=None):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = []
    for b in beams:
        sx, sy = pose[0] + c * b[0] - s * b[1], pose[1] + s * b[0] + c * b[1]
        r = cast(ROOM, sx, sy, pose[2] + b[2], 1e-4, b[4])
        out.append(math.nan if r is None else r + (rng.normal(0, 0.01) if rng is not None else 0.0))
    return np.array(out)


def motion(mean, sd=(0.1, 0.1, math.radians(5))):
    cov = np.diag(np.square(sd))
    chol = cholesky_psd(cov)
    return P.Motion(np.asarray(mean, float), _inverse(chol), chol)


@pytest.mark.parametrize("truth", [(1.2, 1.0, 0.3), (4.0, 3.5, -2.0), (6.8, 2.0, 2.9)])
def test_a_room_scan_is_matched_within_a_cell_from_a_guess_10_cm_and_5_degrees_off(truth):
    beams = laser()
    truth = np.array(truth)
    ends = P.scan_ends(beams, scan_of(truth, beams, np.random.default_rng(1)), RES)
    cells = to_tiles(room_map())
    settings = P.Proposal().vector()
    for dx, dy, dth in [(0.1, 0.0, 5.0), (0.0, -0.1, -5.0), (-0.07, 0.07, 5.0)]:
        x, y, th, _, n = P.hill_climb(cells, GRID.geometry, truth[0] + dx, truth[1] + dy,
                                      truth[2] + math.radians(dth), ends, settings)
        assert math.hypot(x - truth[0], y - truth[1]) < RES and abs(th - truth[2]) < math.radians(1.0), (dx, dy, dth)
        assert n > 0.8 * len(ends)
        # the proposal from a prior whose odometry step lands on that guess: drawn within a cell of the truth
        prior = np.array([[truth[0] + dx - 0.3, truth[1] + dy, truth[2] + math.radians(dth)]])
        m = motion(R.wrap_angle(np.array([0.0, 0.0, 0.0])) + _step(prior[0], truth + (dx, dy, math.radians(dth))))
        poses, ll, ok = np.zeros((1, 3)), np.zeros(1), np.zeros(1, dtype=np.int64)
        P.scan_match(cells[None], GRID.geometry, prior, ends, m, np.zeros((1, 3)), settings, poses, ll, ok)
        assert ok[0] == 1 and math.hypot(*(poses[0, :2] - truth[:2])) < RES, poses


def _step(a, b):
    """Body-frame step from pose a to pose b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([c * (b[0] - a[0]) + s * (b[1] - a[1]), -s * (b[0] - a[0]) + c * (b[1] - a[1]),
                     R.wrap_angle(b[2] - a[2])])


def test_kernels_equal_their_references():
    """field_log_likelihood, hill_climb and scan_match against reference.py on noisy, partly built maps (cells
    flipped at random, so windows find, miss and reject candidates), with a failed match among the particles."""
    rng = np.random.default_rng(5)
    beams = laser(90)
    truth = np.array([3.0, 2.5, 0.7])
    ends = P.scan_ends(beams, scan_of(truth, beams, rng), RES)
    settings = P.Proposal(window=2, temper=0.5).vector()
    maps = []
    for k in range(3):
        q = room_map()
        flip = rng.random(q.shape) < 0.05
        q[flip] = rng.integers(-60, 60, int(flip.sum()))
        maps.append(q)
    maps.append(np.zeros(GRID.shape, dtype=np.int8))  # an empty map: the match fails, the motion model is drawn
    maps = np.array(maps)
    g = GRID.geometry
    for q in maps[:2]:
        for pose in ([3.05, 2.45, 0.75], [2.9, 2.6, 0.6], [0.2, 0.1, -3.0]):
            k_ll, k_n = P.field_log_likelihood(to_tiles(q), g, *pose, ends, settings)
            r_ll, r_n = R.field_log_likelihood(q, g, *pose, ends, settings)
            assert k_n == r_n and k_ll == pytest.approx(r_ll, rel=1e-12, abs=1e-12)
        a = P.hill_climb(to_tiles(q), g, 3.08, 2.43, 0.75, ends, settings)
        b = R.hill_climb(q, g, 3.08, 2.43, 0.75, ends, settings)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    prior = np.array([[2.7, 2.5, 0.7], [2.75, 2.45, 0.68], [2.8, 2.6, 0.72], [2.7, 2.5, 0.7]])
    m = motion([0.3, 0.0, 0.0])
    eps = rng.standard_normal((4, 3))
    out = [(np.zeros((4, 3)), np.zeros(4), np.zeros(4, dtype=np.int64)) for _ in range(2)]
    P.scan_match(to_tiles(maps), g, prior, ends, m, eps, settings, *out[0])
    R.scan_match(maps, g, prior, ends, m, eps, settings, *out[1])
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-9, atol=1e-9)
    assert list(out[0][2]) == list(out[1][2]) == [1, 1, 1, 0]


def test_the_filter_matches_dense_scans_by_default_and_not_four_sonars():
    beams = [NS(x=0.1, y=0.0, angle=a, cone=math.radians(0.5), max_range=8.0, sigma0=0.01, k=0.0)
             for a in np.linspace(-math.pi, math.pi, 90, endpoint=False)]
    truth = np.array([2.0, 1.5, 0.2])
    s = FastSLAM(10, sensor=Sensor(beams, model=SensorModel.laser()), grid=GRID, start=truth, seed=1)
    b = beam_array(beams)
    s.update(scan_of(truth, b))
    step = np.array([0.3, 0.0, 0.05])
    truth2 = truth + [0.3 * math.cos(0.2), 0.3 * math.sin(0.2), 0.05]
    s.step((step + [0.05, -0.03, 0.04], np.diag([0.05, 0.05, 0.05]) ** 2), scan_of(truth2, b))  # odometry off
    assert s.n_matched == 10
    # GMapping's loop: every motion sample (5 cm, 0.05 rad spread about a guess 6 cm and 0.04 rad off) climbed to
    # within about a cell on a map of one scan (its score, exp(-d^2 / 0.05 m^2) a beam, is flat within a cell)
    err = np.hypot(*(s.poses[:, :2] - truth2[:2]).T)
    assert err.max() < 1.5 * RES and err.mean() < RES, err
    from isas_crawler.calibration import default_calibration
    sonar = FastSLAM(10, default_calibration(), seed=1)
    sonar.update([0.5, 0.5, 0.5, 0.5])
    sonar.step("forward", [0.5, 0.5, 0.5, 0.5])
    assert sonar.n_matched == 0


def test_a_growing_grid_follows_the_scans_and_keeps_every_cell_in_place():
    beams = [NS(x=0.0, y=0.0, angle=a, cone=math.radians(0.5), max_range=8.0, sigma0=0.01, k=0.0)
             for a in np.linspace(-math.pi, math.pi, 90, endpoint=False)]
    b = beam_array(beams)
    start = np.array([1.0, 1.0, 0.0])
    s = FastSLAM(3, sensor=Sensor(beams, model=SensorModel.laser()), start=start, seed=2)
    assert s.grid.grow and s.grid.width == 200  # 4 m around the start
    z = scan_of(start, b)
    s.update(z)
    g = s.grid

    def reaches(pose):  # where the scan's beams end (a no-echo: at the laser's 8 m), from the pose
        r = np.where(np.isnan(z), 8.0, z)
        return pose[:2] + b[:, :2] + r[:, None] * np.column_stack([np.cos(b[:, 2]), np.sin(b[:, 2])])

    def holds(grid, pts):
        return (grid.x0 <= pts[:, 0].min() and grid.y0 <= pts[:, 1].min()
                and grid.x0 + grid.width * grid.res >= pts[:, 0].max()
                and grid.y0 + grid.height * grid.res >= pts[:, 1].max())

    pts = reaches(start)
    assert s.n_grown == 1 and holds(g, pts)
    # sized to the scan (8 m x 6 m in x and y, from the room's walls), not to a disc of its 7.7 m longest reading
    # about the pose: GROW_MARGIN on either side, whole tiles, and the beams' bands (under 1 m)
    for extent, cells in ((np.ptp(pts[:, 0]), g.width), (np.ptp(pts[:, 1]), g.height)):
        assert cells * g.res < extent + 2 * GROW_MARGIN + 2 * TILE * g.res + 1.0
    assert (s.best_map() == 1).sum() > 0.8 * np.isfinite(z).sum()  # walls up to 7 m away mapped, none clipped
    before = [s.log_odds(k) for k in range(3)]
    hits_before = s.mean_end_points()  # a laser: GMapping's loop, whose mean end points grow with the maps
    assert hits_before[..., 2].sum() == np.isfinite(z).sum() * 3
    s.poses[:] = [[12.0, 9.0, 0.0]] * 3  # far away: the next scan's reach leaves the grid on two sides
    s._fit_grid(b, z)
    g1 = s.grid
    assert s.n_grown == 2 and g1.x0 == g.x0 and g1.y0 == g.y0 and holds(g1, reaches(np.array([12.0, 9.0])))
    assert g1.height % 8 == 0 and g1.width % 8 == 0 or (g1.height - g.height) % 8 == 0
    for k in range(3):  # every cell where it was in the world, the new ones unknown
        grown = s.log_odds(k)
        assert np.array_equal(grown[:g.height, :g.width], before[k])
        assert not grown[g.height:].any() and not grown[:, g.width:].any()
    hits = s.mean_end_points()
    assert hits.shape == (3,) + g1.shape + (3,) and np.array_equal(hits[:, :g.height, :g.width], hits_before)
    assert hits.sum() == hits_before.sum()


def _noisy_maps(rng, n_maps=3):
    """Room maps with cells flipped at random and random mean end points, then an empty map (a failed match)."""
    maps, hits = [], []
    for _ in range(n_maps):
        q = room_map()
        flip = rng.random(q.shape) < 0.05
        q[flip] = rng.integers(-60, 60, int(flip.sum()))
        maps.append(q)
        h = np.zeros(GRID.shape + (3,), dtype=np.int16)
        h[..., :2] = rng.integers(-8000, 8000, GRID.shape + (2,))
        h[..., 2] = rng.integers(0, 300, GRID.shape).clip(0, P.HIT_CAP)
        hits.append(h)
    maps.append(np.zeros(GRID.shape, dtype=np.int8))
    hits.append(np.zeros(GRID.shape + (3,), dtype=np.int16))
    return np.array(maps), np.array(hits)


def test_gmapping_counts_a_carved_cell_that_holds_end_points_with_hit_q():
    """A room whose walls beams have carved below zero (q = -20, as grazing beams leave a wall seen at a slant) but
    whose cells hold end points: with hit_q 0 no beam finds a cell and the climb cannot start; with hit_q 40
    (the default) the scan is matched within a cell from 10 cm off; at q = -60 (below -hit_q) the walls are not
    found (a few end points beyond a wall, in unknown cells that hold them, still count)."""
    beams = laser()
    truth = np.array([4.0, 3.5, -2.0])
    ends = P.scan_ends(beams, scan_of(truth, beams, np.random.default_rng(1)), RES)
    room = room_map()
    hits = np.zeros((1,) + GRID.shape + (3,), dtype=np.int16)
    E.hit_update(hits, GRID.geometry, truth[None], ends)
    g = GRID.geometry
    for q_wall, hit_q, found in ((-20, 0, False), (-20, 40, True), (-60, 40, False)):
        q = np.where(room > 0, q_wall, room).astype(np.int8)
        settings = P.Proposal(kind="gmapping", score_sigma=0.01, hit_q=hit_q).vector()
        n = P.gm_score(to_tiles(q), hits[0], g, *truth, ends, settings)[2]
        assert (n > 0.8 * len(ends)) if found else n < 0.05 * len(ends), (q_wall, hit_q, n)
        if found:
            x, y, th, _ = P.gm_optimize(to_tiles(q), hits[0], g, truth[0] + 0.1, truth[1], truth[2], ends, settings)
            assert math.hypot(x - truth[0], y - truth[1]) < RES and abs(th - truth[2]) < math.radians(1.0)


def test_gmapping_kernels_equal_their_references():
    """gm_score, gm_optimize, gm_match and hit_update against reference.py on noisy maps with random mean end
    points (candidates found, missed and rejected by the free-cell test), with a failed match among the particles."""
    rng = np.random.default_rng(7)
    beams = laser(90)
    truth = np.array([3.0, 2.5, 0.7])
    ends = P.scan_ends(beams, scan_of(truth, beams, rng), RES)
    maps, hits = _noisy_maps(rng)
    g = GRID.geometry
    tiles = E.EndPoints.from_dense(hits)  # the same mean end points in copy-on-write tiles: the same results exactly
    for kernel, hit_q in ((0, 0), (1, 0), (2, 0), (1, 40)):  # hit_q: cells with end points count down to -40
        settings = P.Proposal(kind="gmapping", kernel=kernel, hit_q=hit_q).vector()
        for p, (q, h) in enumerate(zip(maps[:2], hits[:2])):
            for pose in ([3.05, 2.45, 0.75], [2.9, 2.6, 0.6], [0.2, 0.1, -3.0]):
                a = P.gm_score(to_tiles(q), h, g, *pose, ends, settings)
                b = R.gm_score(q, h, g, *pose, ends, settings)
                assert a[2] == b[2] and a[0] == pytest.approx(b[0], rel=1e-12, abs=1e-12)
                assert a[1] == pytest.approx(b[1], rel=1e-12, abs=1e-12)
                assert P.gm_score(to_tiles(q), tiles.of(p), g, *pose, ends, settings) == a
            a = P.gm_optimize(to_tiles(q), h, g, 3.08, 2.43, 0.75, ends, settings)
            b = R.gm_optimize(q, h, g, 3.08, 2.43, 0.75, ends, settings)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
            assert P.gm_optimize(to_tiles(q), tiles.of(p), g, 3.08, 2.43, 0.75, ends, settings) == a
    start = np.array([[3.1, 2.45, 0.72], [2.95, 2.55, 0.68], [3.0, 2.4, 0.75], [3.0, 2.5, 0.7]])
    for hit_q in (0, 40):
        settings = P.Proposal(kind="gmapping", hit_q=hit_q).vector()
        out = [(start.copy(), np.zeros(4), np.zeros(4, dtype=np.int64)) for _ in range(3)]
        P.gm_match(to_tiles(maps), hits, g, out[0][0], ends, settings, *out[0][1:])
        R.gm_match(maps, hits, g, out[1][0], ends, settings, *out[1][1:])
        P.gm_match(to_tiles(maps), tiles.arrays, g, out[2][0], ends, settings, *out[2][1:])
        for a, b, c in zip(*out):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
            assert np.array_equal(a, c)
        assert list(out[0][2]) == [1, 1, 1, 0] and np.array_equal(out[0][0][3], start[3])  # failed: the sample kept
    h_k, h_r = hits.copy(), hits.copy()
    E.hit_update(h_k, g, out[0][0], ends)
    R.hit_update(h_r, g, out[0][0], ends)
    tiles.update(g, out[0][0], ends)
    assert np.array_equal(h_k, h_r) and not np.array_equal(h_k, hits) and np.array_equal(tiles.dense(), h_k)


def test_the_cached_score_is_the_score_bit_for_bit():
    """gm_score_cached (the hill climb's) against gm_score along a walk of poses that keeps one map and scan: steps
    of a few cells, of part of a cell and of none, turns, so beams hit, miss and evict every way of their cache."""
    rng = np.random.default_rng(11)
    beams = laser(90)
    ends = P.scan_ends(beams, scan_of(np.array([3.0, 2.5, 0.7]), beams, rng), RES)
    maps, hits = _noisy_maps(rng, 1)
    g = GRID.geometry
    for kernel, hit_q in ((0, 0), (1, 40), (3, 40)):
        settings = P.Proposal(kind="gmapping", kernel=kernel, hit_q=hit_q).vector()
        cache = P.gm_cache(len(ends), kernel)
        pose = np.array([3.05, 2.45, 0.75])
        for k in range(300):
            step = [0.1, 0.02, 0.004, 0.0][k % 4]
            pose = pose + rng.normal(0, step, 3) * [1, 1, 0.5]
            a = P.gm_score_cached(to_tiles(maps[0]), hits[0], g, *pose, ends, settings, cache)
            assert a == P.gm_score(to_tiles(maps[0]), hits[0], g, *pose, ends, settings)
        assert cache[5][0] == 300 and (cache[1] >= 0).all()  # 300 evaluations, every way of every beam filled


def test_mean_end_points_converge_to_the_hits_within_their_cells():
    g = GRID.geometry
    hits = np.zeros((1,) + GRID.shape + (3,), dtype=np.int16)
    rng = np.random.default_rng(3)
    pts = np.array([1.013, 2.031]) + rng.normal(0, 0.004, (400, 2))  # one cell, around a point off its centre
    for x, y in pts:
        E.hit_update(hits, g, np.zeros((1, 3)), np.array([[x, y, x, y]]))
    i, j = GRID.world_to_cell(1.013, 2.031)
    unit = RES / P.HIT_SCALE
    mean = np.array(GRID.cell_to_world(i, j)) + hits[0, i, j, :2] * unit
    assert hits[0, i, j, 2] == P.HIT_CAP and np.hypot(*(mean - pts.mean(0))) < 0.001
    assert hits[0].sum() == hits[0, i, j].sum()  # no other cell touched


@pytest.mark.parametrize("truth", [(1.2, 1.0, 0.3), (4.0, 3.5, -2.0), (6.8, 2.0, 2.9)])
def test_gmapping_matches_a_room_scan_within_a_cell_from_a_guess_10_cm_and_5_degrees_off(truth):
    beams = laser()
    truth = np.array(truth)
    ends = P.scan_ends(beams, scan_of(truth, beams, np.random.default_rng(1)), RES)
    cells = to_tiles(room_map())
    hits = np.zeros((1,) + GRID.shape + (3,), dtype=np.int16)  # the mean end points, as scans from elsewhere left them
    rng = np.random.default_rng(2)
    for pose in ([2.0, 2.0, 0.0], [5.0, 4.0, 1.0], [7.0, 1.0, 2.5], [3.5, 5.0, -1.5]):
        E.hit_update(hits, GRID.geometry, np.array([pose]), P.scan_ends(beams, scan_of(pose, beams, rng), RES))
    hits = hits[0]
    # a sharper score than GMapping's 0.05 m^2 (the default): at 0.05 the climb stops on a ridge 5.6 cm off from the
    # third guess at the third pose, where the truth scores 174.6 against its 171.0 (docs/slam.md)
    settings = P.Proposal(kind="gmapping", score_sigma=0.01).vector()
    for dx, dy, dth in [(0.1, 0.0, 5.0), (0.0, -0.1, -5.0), (-0.07, 0.07, 5.0)]:
        x, y, th, score = P.gm_optimize(cells, hits, GRID.geometry, truth[0] + dx, truth[1] + dy,
                                        truth[2] + math.radians(dth), ends, settings)
        assert math.hypot(x - truth[0], y - truth[1]) < RES and abs(th - truth[2]) < math.radians(1.0), (dx, dy, dth)
        assert score > 0.8 * len(ends)
