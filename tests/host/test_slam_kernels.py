"""Each numba kernel of isas_crawler.slam against its obvious numpy reference, and the resampler's statistics."""
import math
from types import SimpleNamespace as NS

import numpy as np
import pytest
from numba import njit

from isas_crawler.slam import kernels as K
from isas_crawler.slam import reference as R
from isas_crawler.slam.beams import B_TAN_HALF, beam_array
from isas_crawler.calibration import default_calibration
from isas_crawler.slam.fastslam import Contact, FastSLAM
from isas_crawler.slam.grid import (LINE, GridSpec, from_tiles, map_bytes, q_to_probability, tile_flags, to_tiles,
                                    zeros_maps)
from isas_crawler.slam.memory import prefetch, stream_copy
from isas_crawler.slam.sensor_model import (MODE_HEURISTIC, MODE_MAP_ONLY, MODE_SONAR, P_FACE_COS2, P_Q_CONFIRMED, P_Q_GUARD,
                                            ModelArrays, SensorModel)

NOISE = NS(sigma0=0.003, k=0.01)


def arrays(params, mode=MODE_SONAR):
    """The kernels' model record for a parameter vector (SensorModel.arrays does the same from a SensorModel)."""
    return ModelArrays(params, q_to_probability(), mode)


def sonar_beams(n=4, cone=math.radians(15), max_range=1.2):
    return beam_array([NS(x=0.07 * math.cos(a), y=0.05 * math.sin(a), angle=a, cone=cone, max_range=max_range)
                       for a in np.linspace(0, 2 * math.pi, n, endpoint=False)], NOISE)


def sparse_maps(rng, n, shape, share=0.03):
    """Mostly unknown maps with some free cells and a few occupied ones, like a map being built."""
    maps = np.zeros((n,) + shape, dtype=np.int8)
    u = rng.random(maps.shape)
    maps[u < 0.4] = rng.integers(-60, 0, int((u < 0.4).sum()))
    maps[u > 1 - share] = rng.integers(1, 90, int((u > 1 - share).sum()))
    return maps


@pytest.mark.parametrize("mode", [MODE_SONAR, MODE_HEURISTIC, MODE_MAP_ONLY])
@pytest.mark.parametrize("n_beams", [1, 4, 7])
def test_scan_update_matches_reference(mode, n_beams):
    rng = np.random.default_rng(10 + n_beams + 100 * mode)
    g = GridSpec.around(0.0, 0.0, 2.0, 0.02)
    n = 6
    maps = sparse_maps(rng, n, g.shape)
    poses = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-math.pi, math.pi, n)])
    beams = sonar_beams(n_beams)
    z = rng.uniform(0.05, 1.1, n_beams)
    if n_beams > 1:
        z[::3] = np.nan  # no echo
        z[1] = 1.5  # beyond max range: no echo too
    prob = q_to_probability()
    # the default model (its multipath guard fires often on these random maps), one without the guard, one that
    # carves free space only near the axis, narrower than the beams' 15°), and one that past 0.4 m only clears occupied evidence (clear_range)
    for model in (SensorModel(), SensorModel(l_guard=0.0), SensorModel(l_guard=0.0, carve_cone=math.radians(6)),
                  SensorModel(free_range=0.4, clear_range=math.inf, carve_cone=math.radians(10)),
                  SensorModel(w_oblique=0.8, w_long=0.3), SensorModel(face_angle=math.radians(20), w_face=0.7)):
        params = model.vector()
        m_k, m_r = to_tiles(maps), maps.copy()
        l_k, l_r = np.zeros(n), np.zeros(n)
        K.scan_update(m_k, g.geometry, poses, beams, z, arrays(params, mode), l_k)
        R.scan_update(m_r, g.geometry, poses, beams, z, arrays(params, mode), l_r)
        # a tile flag may be stale (1 over a tile carved free) but never 0 over an occupied cell
        exact = tile_flags(to_tiles(m_r), g.height, g.width)
        assert np.all(tile_flags(m_k, g.height, g.width) >= exact) and exact.sum() > 0
        m_k = from_tiles(m_k, g.height, g.width)
        assert np.array_equal(m_k, m_r)
        assert (m_k != maps).sum() > (50 if model == SensorModel(l_guard=0.0) else 10) * n_beams  # cells changed
        np.testing.assert_allclose(l_k, l_r, rtol=1e-12, atol=1e-12)
        if mode == MODE_MAP_ONLY:
            assert np.all(l_k == 0.0)
        else:
            assert np.ptp(l_k) > 0  # particles at different poses get different weights


def test_beam_log_likelihood_prefers_the_true_range():
    """One occupied arc at 0.5 m ahead: a reading of 0.5 m is far more likely than 0.3 m or 0.8 m."""
    g = GridSpec.around(0.0, 0.0, 2.0, 0.02)
    grid = np.zeros(g.shape, dtype=np.int8)
    rows, cols = np.indices(g.shape)
    x, y = g.cell_to_world(rows, cols)
    grid[(np.abs(x - 0.5) < 0.011) & (np.abs(y) < 0.3)] = 40
    grid[(x > 0) & (x < 0.48) & (np.abs(y) < 0.3)] = -40
    beam = sonar_beams(1)[0].copy()
    beam[0:2] = 0.0
    params = SensorModel(temper=1.0).vector()
    pose = np.zeros(3)
    prob = q_to_probability()
    tw = g.tiles[1]
    ll = {z: K.beam_update(to_tiles(grid), g.geometry, pose, beam, z, arrays(params))[0] for z in (0.3, 0.5, 0.8)}
    for z, v in ll.items():
        assert v == pytest.approx(R.beam_log_likelihood(grid, g.geometry, pose, beam, z, arrays(params)), abs=1e-12)
    assert ll[0.5] > ll[0.3] + 3 and ll[0.5] > ll[0.8] + 3
    no_echo = K.beam_update(to_tiles(grid), g.geometry, pose, beam, math.nan, arrays(params))[0]
    assert no_echo == pytest.approx(math.log(SensorModel().p_noecho_obstacle))


def test_a_tentative_cell_before_a_confirmed_wall_mixes_the_two_expected_ranges():
    """A weak cell (q below l_confirmed) at 0.3 m in front of a confirmed wall at 0.5 m: a reading of 0.5 m gets
    w_tentative p(z | 0.3) + (1 - w_tentative) p(z | 0.5), so it stays likely; with w_tentative = 1 (the plain
    nearest-cell model) it is as unlikely as a random reading. Once the cell is confirmed, the mixture is gone."""
    g = GridSpec.around(0.0, 0.0, 2.0, 0.02)
    rows, cols = np.indices(g.shape)
    x, y = g.cell_to_world(rows, cols)
    beam = sonar_beams(1)[0].copy()
    beam[0:2] = 0.0
    pose = np.zeros(3)
    prob = q_to_probability()
    q_sure = SensorModel().vector()[P_Q_CONFIRMED]

    def ll(model, q_weak, z=0.5):
        grid = np.zeros(g.shape, dtype=np.int8)
        grid[(np.abs(x - 0.5) < 0.011) & (np.abs(y) < 0.3)] = 40
        grid[(np.abs(x - 0.3) < 0.011) & (np.abs(y) < 0.011)] = q_weak
        params = model.vector()
        k = K.beam_update(to_tiles(grid), g.geometry, pose, beam, z, arrays(params))[0]
        assert k == pytest.approx(R.beam_log_likelihood(grid, g.geometry, pose, beam, z, arrays(params)), abs=1e-12)
        return k

    m = SensorModel(temper=1.0)
    weak = ll(m, int(q_sure) - 1)
    plain = ll(SensorModel(temper=1.0, w_tentative=1.0), int(q_sure) - 1)
    sure = ll(m, int(q_sure))
    wall = ll(m, 0)  # the wall alone
    assert wall > plain + 3  # the weak cell at 0.3 m cannot explain a 0.5 m reading; the wall can
    assert math.exp(weak) == pytest.approx(m.w_tentative * math.exp(plain) + (1 - m.w_tentative) *
                                           math.exp(wall), rel=1e-9)
    assert weak > plain + 3 and weak > sure + 3  # the plain model and a confirmed cell: the reading is unlikely
    assert sure == pytest.approx(ll(SensorModel(temper=1.0, w_tentative=1.0), int(q_sure)), abs=1e-12)


def test_cone_covers_exactly_the_reference_cells():
    """The row-interval walk visits every cell of the reference mask: a map-only update from an all-zero map
    touches exactly the cells the reference's full-grid mask selects, at many headings and cone widths."""
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    params = SensorModel(free_range=5.0).vector()
    prob = q_to_probability()
    rng = np.random.default_rng(3)
    for cone in (math.radians(0.2), math.radians(15), math.radians(60), math.radians(150)):
        for ang in rng.uniform(-math.pi, math.pi, 6).tolist() + [0.0, math.pi / 2, -math.pi / 2, math.pi]:
            beam = beam_array([NS(x=0.0, y=0.0, angle=ang, cone=cone, max_range=2.0)], NOISE)[0]
            pose = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0.0])
            a = to_tiles(np.zeros(g.shape, dtype=np.int8))
            b = np.zeros(g.shape, dtype=np.int8)
            K.beam_update(a, g.geometry, pose, beam, 1.3, arrays(params, MODE_MAP_ONLY))
            a = from_tiles(a, g.height, g.width)
            R.beam_map_update(b, g.geometry, pose, beam, 1.3, arrays(params, MODE_MAP_ONLY))
            assert np.array_equal(a, b), (cone, ang)
            mask, _ = R.cone_mask(g.geometry, pose, beam, 1.3 + R.band_half_width(1.3, beam, params, g.res))
            assert np.array_equal(a != 0, mask)


def test_inverse_model_free_inside_occupied_band_nothing_beyond():
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    model = SensorModel()
    params = model.vector()
    beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=math.radians(15), max_range=2.0)], NOISE)[0]
    tiles = to_tiles(np.zeros(g.shape, dtype=np.int8))
    K.beam_update(tiles, g.geometry, np.zeros(3), beam, 1.0, arrays(params, MODE_MAP_ONLY))
    grid = from_tiles(tiles, g.height, g.width)
    row = g.world_to_cell(0.0, 0.0)[0]
    _, c_free = g.world_to_cell(0.5, 0.0)
    _, c_occ = g.world_to_cell(1.0, 0.0)
    _, c_far = g.world_to_cell(1.2, 0.0)
    q_occ = K.occupied_increment(1.0, beam[3], g.res, params)
    assert 1 <= q_occ < params[0]  # a 15 degree arc at 1 m spreads its evidence
    assert grid[row, c_free] == params[1] and grid[row, c_occ] == q_occ and grid[row, c_far] == 0
    assert K.occupied_increment(1.0, math.tan(math.radians(0.1)), g.res, params) == params[0]  # laser: all
    # no echo: free evidence only, and only up to noecho_free_range (default 0: none at all, a smooth wall at a
    # slant gives no echo either)
    for model in (SensorModel(noecho_free_range=0.6), SensorModel()):
        tiles[:] = 0
        K.beam_update(tiles, g.geometry, np.zeros(3), beam, math.nan, arrays(model.vector(), MODE_MAP_ONLY))
        grid = from_tiles(tiles, g.height, g.width)
        assert grid.max() == 0 and (grid[row, g.world_to_cell(0.3, 0.0)[1]] < 0) == (model.noecho_free_range > 0.3)
        assert grid[row, g.world_to_cell(model.noecho_free_range + 0.05, 0.0)[1]] == 0


def test_log_odds_saturate():
    g = GridSpec.around(0.0, 0.0, 2.0, 0.02)
    beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=math.radians(15), max_range=2.0)], NOISE)[0]
    tiles = to_tiles(np.zeros(g.shape, dtype=np.int8))
    for _ in range(80):
        K.beam_update(tiles, g.geometry, np.zeros(3), beam, 0.5, SensorModel().arrays(MODE_MAP_ONLY))
    assert tiles.max() == 127 and tiles.min() == -127


def test_tile_layout_round_trips_and_matches_the_kernel_index():
    rng = np.random.default_rng(8)
    for h, w in ((16, 16), (13, 29), (200, 200)):
        q = rng.integers(-127, 128, (3, h, w)).astype(np.int8)
        t = to_tiles(q)
        assert np.array_equal(from_tiles(t, h, w), q)
        tw = -(-w // 8)
        for i, j in ((0, 0), (h - 1, w - 1), (h // 2, w // 3)):
            assert t[1, K.tile_row(i, tw) + K.tile_col(j)] == q[1, i, j]
            flag = t[1, K.flag_base(h, tw) + (i >> 3) * tw + (j >> 3)]
            assert flag == int((q[1, i // 8 * 8:i // 8 * 8 + 8, j // 8 * 8:j // 8 * 8 + 8] > 0).any())
        assert t.shape[-1] == GridSpec(0.0, 0.0, 0.02, h, w).bytes_per_map
        n_tiles = -(-h // 8) * tw
        assert t.shape[-1] % LINE == 0 and not t[..., n_tiles * 65:].any()  # cells, flags, then zero padding


def test_filter_maps_start_on_cache_lines_so_a_tile_is_one_line():
    for n, (h, w) in ((1, (13, 29)), (7, (200, 200))):
        m = zeros_maps(n, h, w)
        assert m.shape == (n, map_bytes(h, w)) and m.dtype == np.int8 and not m.any()
        assert all(row.ctypes.data % LINE == 0 for row in m)
    s = FastSLAM(5, default_calibration(), grid=GridSpec.around(0.0, 0.0, 1.0))
    assert all(row.ctypes.data % LINE == 0 for row in s.maps)


def test_stream_copy_copies_whole_lines():
    src = zeros_maps(1, 40, 40)[0]
    src[:] = np.random.default_rng(4).integers(-128, 128, src.shape)
    dst = zeros_maps(1, 40, 40)[0]
    njit(lambda d, s: stream_copy(d, s))(dst, src)
    assert np.array_equal(dst, src) and dst.size % LINE == 0


def test_prefetch_changes_nothing_even_past_the_end():
    @njit
    def touch(a):
        for i in range(a.size + 256):
            prefetch(a, i)
        return a.sum()

    a = np.arange(100, dtype=np.int8)
    assert touch(a) == np.arange(100, dtype=np.int8).sum() and np.array_equal(a, np.arange(100, dtype=np.int8))


def _propagation_case(seed, n):
    """n random poses, their standard-normal draws and a step's Cholesky factor (the propagate tests' set-up)."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.normal(size=n), rng.normal(size=n), rng.uniform(-math.pi, math.pi, n)])
    eps = rng.standard_normal((n, 3))
    chol = np.linalg.cholesky(np.diag([1e-4, 4e-5, 1e-3]) + 1e-6)
    return rng, poses, eps, chol


def test_propagate_matches_reference_and_models_compose():
    from isas_crawler.kinematics import compose
    _, poses, eps, chol = _propagation_case(5, 50)
    mean = np.array([0.03, -0.01, 0.2])
    a, b = poses.copy(), poses.copy()
    K.propagate(a, eps, mean, chol)
    R.propagate(b, eps, mean, chol)
    np.testing.assert_allclose(a, b, atol=1e-13)
    np.testing.assert_allclose(a, compose(poses, mean + eps @ chol.T), atol=1e-13)


def test_propagate_each_moves_each_particle_by_its_own_mean():
    from isas_crawler.kinematics import compose
    rng, poses, eps, chol = _propagation_case(6, 40)
    means = np.array([0.02, 0.01, -0.3]) + rng.normal(scale=0.02, size=(40, 3))
    a, b = poses.copy(), poses.copy()
    K.propagate_each(a, eps, means, chol)
    R.propagate_each(b, eps, means, chol)
    np.testing.assert_allclose(a, b, atol=1e-13)
    np.testing.assert_allclose(a, compose(poses, means + eps @ chol.T), atol=1e-13)
    c = poses.copy()
    K.propagate_each(c, eps, np.tile(means[0], (40, 1)), chol)  # one mean for all: propagate's step
    K.propagate(poses, eps, means[0], chol)
    np.testing.assert_array_equal(c, poses)


def test_frame_convention_forward_at_90_degrees_moves_plus_y():
    """Body x forward, y left, theta CCW: translation first, then rotation."""
    p = np.array([[1.0, 2.0, math.pi / 2]])
    K.propagate(p, np.zeros((1, 3)), np.array([0.1, 0.05, math.pi / 2]), np.zeros((3, 3)))
    np.testing.assert_allclose(p[0], [1.0 - 0.05, 2.1, -math.pi], atol=1e-12)


def test_normalise_and_effective_sample_size():
    rng = np.random.default_rng(2)
    lw = rng.normal(scale=30, size=1000)
    w = K.normalise_log_weights(lw)
    np.testing.assert_allclose(w, R.normalise_log_weights(lw), rtol=1e-10, atol=1e-300)
    assert w.sum() == pytest.approx(1.0)
    assert K.effective_sample_size(w) == pytest.approx(R.effective_sample_size(w))
    assert K.effective_sample_size(np.full(100, 0.01)) == pytest.approx(1.0)
    one = np.zeros(100)
    one[7] = 1.0
    assert K.effective_sample_size(one) == pytest.approx(0.01)
    half = np.zeros(100)
    half[:50] = 0.02
    assert K.effective_sample_size(half) == pytest.approx(0.5)


def test_systematic_resample_matches_reference_and_is_unbiased():
    rng = np.random.default_rng(4)
    n = 200
    w = rng.gamma(0.5, size=n)
    w /= w.sum()
    for u0 in (0.0, 0.3, 0.999999):
        idx = K.systematic_resample(w, u0)
        assert np.array_equal(idx, R.systematic_resample(w, u0))
        assert np.all(np.diff(idx) >= 0)
        # low variance: every count is floor or ceil of N w_i
        counts = np.bincount(idx, minlength=n)
        assert np.all(np.abs(counts - n * w) < 1.0 + 1e-9)
    # unbiased: the mean count over u0 approaches N w_i
    mean_counts = np.mean([np.bincount(K.systematic_resample(w, u), minlength=n)
                           for u in rng.random(4000)], axis=0)
    np.testing.assert_allclose(mean_counts, n * w, atol=0.05)


def test_plan_copies_and_copy_maps_in_place():
    rng = np.random.default_rng(6)
    n = 64
    w = rng.gamma(0.3, size=n)
    w /= w.sum()
    idx = K.systematic_resample(w, 0.41)
    parent, src, dst = K.plan_copies(idx)
    p_r, s_r, d_r = R.plan_copies(idx)
    assert np.array_equal(parent, p_r) and np.array_equal(src, s_r) and np.array_equal(dst, d_r)
    # the resampled population, as a multiset, is exactly the drawn one; no source is overwritten
    assert sorted(parent.tolist()) == sorted(idx.tolist())
    assert not set(src.tolist()) & set(dst.tolist())
    aligned = zeros_maps(n, 13, 29)  # whole cache lines: streaming stores
    aligned[:] = rng.integers(-127, 128, aligned.shape)
    for maps in (aligned, rng.integers(-127, 128, (n, 35)).astype(np.int8)):  # and a plain copy
        expect = maps[parent].copy()
        K.copy_maps(maps, src, dst)
        assert np.array_equal(maps, expect)


def test_no_echo_cone_test_finds_exactly_the_reference_cells():
    """_cone_has_occupied (tile flags, widened-cone pruning) against reference.cone_mask, with the occupied cell
    on the cone's border (just in or just out), for narrow to wide cones, short to long ranges, sensors near and
    off the grid's edge."""
    rng = np.random.default_rng(21)
    g = GridSpec.around(0.0, 0.0, 1.0, 0.02)
    outcomes = []
    for trial in range(400):
        ang = rng.uniform(-math.pi, math.pi)
        cone = math.radians(rng.choice([0.5, 5.0, 15.0, 60.0, 150.0]))
        r_cap = rng.uniform(0.05, 1.2)
        pose = np.array([rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), ang])
        beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=cone, max_range=2.0)], NOISE)[0]
        mask, _ = R.cone_mask(g.geometry, pose, beam, r_cap)
        grown = _dilate(mask)
        border = np.argwhere(grown & ~_erode(mask))
        if len(border) == 0:
            continue
        q = np.zeros(g.shape, dtype=np.int8)
        i, j = border[rng.integers(len(border))]
        q[i, j] = 5
        tiles = to_tiles(q)
        got = K._cone_has_occupied(tiles, g.geometry, pose[0], pose[1], math.cos(ang), math.sin(ang),
                                   beam[B_TAN_HALF], r_cap)
        assert got == bool(mask[i, j]), (trial, pose, cone, r_cap, (i, j))
        outcomes.append(got)
    assert 100 < sum(outcomes) < len(outcomes) - 100  # both sides of the border were tried


def _dilate(m):
    p = np.pad(m, 1)
    return m | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]


def _erode(m):
    return ~_dilate(~m)


def assert_one_beam_matches_the_reference(base, g, pose, beam, z, params, case):
    """One beam from pose on a copy of map base: the kernel's map bit-identical to the reference's and its
    log-likelihood equal (case names the trial in a failure)."""
    m_r = base.copy()
    ll_r = R.beam_log_likelihood(m_r, g.geometry, pose, beam, z, arrays(params))
    R.beam_map_update(m_r, g.geometry, pose, beam, z, arrays(params, MODE_MAP_ONLY))
    m_k = to_tiles(base)
    ll_k, _, _ = K.beam_update(m_k, g.geometry, pose, beam, z, arrays(params))
    assert np.array_equal(from_tiles(m_k, g.height, g.width), m_r), case
    assert ll_k == pytest.approx(ll_r, rel=1e-12, abs=1e-12), case


def test_cone_cells_match_the_reference_for_many_geometries():
    """One beam at a time on a map with walls: exact angles (0, 45, 90 degrees: the rows' bounds meet cell centres),
    narrow to wide cones, short to long readings and no echo, sensors near the grid's edge; maps bit-identical
    and the log-likelihood equal to the reference's."""
    rng = np.random.default_rng(33)
    g = GridSpec.around(0.0, 0.0, 1.2, 0.02)
    params = SensorModel().vector()
    prob = q_to_probability()
    base = sparse_maps(rng, 1, g.shape, share=0.01)[0]
    for trial in range(300):
        exact = trial % 3 == 0
        ang = rng.integers(-4, 5) * math.pi / 4 if exact else rng.uniform(-math.pi, math.pi)
        xy = np.round(rng.uniform(-0.7, 0.7, 2) / g.res) * g.res if exact else rng.uniform(-0.7, 0.7, 2)
        pose = np.array([xy[0], xy[1], ang])
        cone = math.radians(rng.choice([0.5, 5.0, 15.0, 60.0, 150.0]))
        beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=cone, max_range=1.0)], NOISE)[0]
        z = math.nan if trial % 7 == 0 else rng.uniform(0.02, 1.1)
        assert_one_beam_matches_the_reference(base, g, pose, beam, z, params, (trial, pose, cone, z))


def test_stop_at_walls_matches_reference_and_stops_a_body_at_its_own_map():
    """The map-aware motion model: kernel (tile flags, a reach test first) against the reference (every piece
    against the whole grid), on particles walking towards, along and away from walls of their own maps."""
    rng = np.random.default_rng(41)
    g = GridSpec.around(0.0, 0.0, 1.2, 0.02)
    n = 200
    maps = sparse_maps(rng, n, g.shape, share=0.002)
    rows, cols = np.indices(g.shape)
    x, y = g.cell_to_world(rows, cols)
    maps[:, np.abs(x - 0.3) < 0.011] = 60  # a wall at x = 0.3 in every map
    maps[: n // 2, np.abs(y + 0.2) < 0.011] = 25  # and one at y = -0.2 in half of them
    before = np.column_stack([rng.uniform(-0.3, 0.35, n), rng.uniform(-0.35, 0.35, n), rng.uniform(-3, 3, n)])
    step = rng.uniform(-0.05, 0.05, (n, 2))
    after = before.copy()
    after[:, :2] += step
    after[:, 2] += 0.1
    p_k, p_r = after.copy(), after.copy()
    tiles = to_tiles(maps)
    s_k = K.stop_at_walls(tiles, g.geometry, before, p_k, 0.07, 20, 0.002)
    s_r = R.stop_at_walls(maps, g.geometry, before, p_r, 0.07, 20, 0.002)
    assert np.array_equal(p_k, p_r) and s_k == s_r and 10 < s_k < n - 10
    moved = np.any(p_k != after, axis=1)
    assert moved.sum() == s_k and np.all(p_k[:, 2] == after[:, 2])  # only positions change, only of those stopped
    one = np.array([[0.18, 0.1, 0.0]])
    end = np.array([[0.26, 0.1, 0.0]])
    K.stop_at_walls(tiles[:1], g.geometry, one, end, 0.07, 20, 0.002)
    wall_x = g.cell_to_world(0, g.world_to_cell(0.3, 0.1)[1])[0]  # the centre of the wall's cells
    assert wall_x - 0.07 - 0.002 <= end[0, 0] < wall_x - 0.07 and end[0, 1] == 0.1


def test_filter_with_a_body_radius_keeps_particles_out_of_their_walls():
    g = GridSpec.around(0.0, 0.0, 1.2, 0.02)
    s = FastSLAM(50, default_calibration(), grid=g, seed=3, contact=Contact(0.07))
    rows, cols = np.indices(g.shape)
    x, _ = g.cell_to_world(rows, cols)
    s.maps[:] = to_tiles(np.where(np.abs(x - 0.2) < 0.011, 60, 0).astype(np.int8))
    for _ in range(8):  # 24 cm ahead, a wall 20 cm ahead
        s.predict("forward")
    assert s.n_stopped > 0 and s.poses[:, 0].max() < 0.2 - 0.07 + 0.011
    with pytest.raises(ValueError, match="body_radius"):
        Contact(-1.0)


@pytest.mark.parametrize("shape", [(8, 300), (300, 8), (40, 160), (160, 40), (97, 103), (1, 64), (64, 1)])
def test_long_beams_over_grids_of_every_aspect_ratio_match_the_reference(shape):
    """The scratch for a cone's line bounds holds one line per row of the grid *or per column*: a beam pointing
    nearer to y than to x is walked by columns (walk_frame), and on a wide, short grid a long reading crosses
    more columns than the grid has rows. Until the scratch was sized by the longer side, this wrote past it.
    Long readings (up to the grid's diagonal and beyond), at every heading, from inside and outside the grid,
    narrow and wide cones: the maps and likelihoods equal the reference's."""
    h, w = shape
    g = GridSpec(-0.5 * w * 0.02, -0.5 * h * 0.02, 0.02, h, w)
    diag = math.hypot(h, w) * 0.02
    rng = np.random.default_rng(h * 1000 + w)
    base = sparse_maps(rng, 1, g.shape, share=0.01)[0]
    params = SensorModel(free_range=2 * diag).vector()
    for trial in range(40):
        ang = trial * math.pi / 20 + rng.uniform(-0.01, 0.01)
        cone = math.radians(rng.choice([0.2, 1.0, 15.0, 60.0]))
        beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=cone, max_range=2 * diag)], NOISE)[0]
        pose = np.array([rng.uniform(-0.6, 0.6) * w * 0.02, rng.uniform(-0.6, 0.6) * h * 0.02, ang])
        z = math.nan if trial % 9 == 0 else rng.uniform(0.5, 1.5) * diag
        assert_one_beam_matches_the_reference(base, g, pose, beam, z, params, (trial, pose, cone, z))
    # the whole filter on the same grid: many long beams per scan through scan_update's per-chunk scratch
    beams = beam_array([NS(x=0.0, y=0.0, angle=a, cone=math.radians(0.5), max_range=2 * diag)
                        for a in np.linspace(-math.pi, math.pi, 90, endpoint=False)], NOISE)
    poses = np.column_stack([rng.uniform(-0.3, 0.3, 5) * w * 0.02, rng.uniform(-0.3, 0.3, 5) * h * 0.02,
                             rng.uniform(-math.pi, math.pi, 5)])
    z = rng.uniform(0.5, 1.5, 90) * diag
    maps = sparse_maps(rng, 5, g.shape, share=0.01)
    m_k, m_r, l_k, l_r = to_tiles(maps), maps.copy(), np.zeros(5), np.zeros(5)
    K.scan_update(m_k, g.geometry, poses, beams, z, arrays(params), l_k)
    R.scan_update(m_r, g.geometry, poses, beams, z, arrays(params), l_r)
    assert np.array_equal(from_tiles(m_k, g.height, g.width), m_r)
    np.testing.assert_allclose(l_k, l_r, rtol=1e-12, atol=1e-12)
    # the facing walls' likelihood (SensorModel.face_angle) on the same grid, with walls to read directions off
    for p in range(5):
        for _ in range(3):
            a, b = (rng.uniform(-0.45, 0.45, 2) * (w * 0.02, h * 0.02) for _ in range(2))
            maps[p] = np.maximum(maps[p], _wall_map(g, a, b, 50))
    params = SensorModel(free_range=2 * diag, face_angle=math.radians(20), w_face=0.7).vector()
    m_k, m_r, l_k, l_r = to_tiles(maps), maps.copy(), np.zeros(5), np.zeros(5)
    K.scan_update(m_k, g.geometry, poses, beams, z, arrays(params), l_k)
    R.scan_update(m_r, g.geometry, poses, beams, z, arrays(params), l_r)
    assert np.array_equal(from_tiles(m_k, g.height, g.width), m_r)
    np.testing.assert_allclose(l_k, l_r, rtol=1e-12, atol=1e-12)


def test_a_scratch_too_small_for_the_cone_is_refused_not_overrun():
    """beam_update_into checks its scratch against the lines it is about to write (a guard, not a silent
    overrun), and scratch() gives the longer side's lines."""
    g = GridSpec(-3.0, -0.1, 0.02, 10, 300)
    assert K.scratch(g.geometry).shape == (300, 6)
    beam = beam_array([NS(x=0.0, y=0.0, angle=math.pi / 2 - 0.05, cone=math.radians(1), max_range=10.0)], NOISE)[0]
    pose = np.array([0.0, -2.0, 0.0])  # below the grid, looking up and across it: walked by columns
    cells = to_tiles(np.zeros(g.shape, dtype=np.int8))
    model = arrays(SensorModel(free_range=10.0).vector())
    with pytest.raises(ValueError, match="scratch"):
        K.beam_update_into(cells, g.geometry, pose, 1.0, 0.0, beam, 6.0, model, np.empty((g.height, 6), np.int64),
                           cells)
    K.beam_update_into(cells, g.geometry, pose, 1.0, 0.0, beam, 6.0, model, K.scratch(g.geometry), cells)


def test_carve_cone_carves_free_space_only_near_the_axis():
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=math.radians(30), max_range=2.0)], NOISE)[0]
    row = g.world_to_cell(0.0, 0.0)[0]
    edge_row = g.world_to_cell(0.0, 0.6 * math.tan(math.radians(12)))[0]  # 12° off the axis at 0.6 m
    _, c = g.world_to_cell(0.6, 0.0)
    for carve, edge_free in ((0.0, True), (math.radians(10), False)):
        model = SensorModel(carve_cone=carve)
        tiles = to_tiles(np.zeros(g.shape, dtype=np.int8))
        K.beam_update(tiles, g.geometry, np.zeros(3), beam, 0.9, arrays(model.vector(), MODE_MAP_ONLY))
        grid = from_tiles(tiles, g.height, g.width)
        assert grid[row, c] < 0  # on the axis: free either way
        assert (grid[edge_row, c] < 0) == edge_free
        q = np.zeros(g.shape, dtype=np.int8)
        R.beam_map_update(q, g.geometry, np.zeros(3), beam, 0.9, arrays(model.vector(), MODE_MAP_ONLY))
        assert np.array_equal(q, grid)
        assert grid.max() > 0  # the occupied band keeps the whole cone


def test_past_free_range_a_reading_clears_occupied_evidence_but_marks_nothing_free():
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=math.radians(30), max_range=2.0)], NOISE)[0]
    row = g.world_to_cell(0.0, 0.0)[0]
    cols = [g.world_to_cell(x, 0.0)[1] for x in (0.3, 0.8, 0.9, 1.15)]  # free, unknown, phantom, far phantom
    for model, cleared in ((SensorModel(free_range=0.6), (False, False)),
                           (SensorModel(free_range=0.6, clear_range=1.0), (True, False)),
                           (SensorModel(free_range=0.6, clear_range=math.inf), (True, True))):
        params = model.vector()
        qf, q_guard = int(params[1]), int(params[P_Q_GUARD])  # l_free, l_guard in int8 steps
        p = q_guard - 1  # tentative evidence (a confirmed cell would guard the space behind it: the next test)
        q = np.zeros(g.shape, dtype=np.int8)
        q[row, cols[2]] = q[row, cols[3]] = p  # occupied evidence the reading passed through
        q[row, cols[3] + 1] = 3  # a cell cleared past zero stays unknown
        tiles = to_tiles(q)
        K.beam_update(tiles, g.geometry, np.zeros(3), beam, 1.4, arrays(params, MODE_MAP_ONLY))
        got = from_tiles(tiles, g.height, g.width)
        R.beam_map_update(q, g.geometry, np.zeros(3), beam, 1.4, arrays(params, MODE_MAP_ONLY))
        assert np.array_equal(q, got)
        assert got[row, cols[0]] < 0 and got[row, cols[1]] == 0  # past free_range nothing turns free
        assert got[row, cols[2]] == (max(p + qf, 0) if cleared[0] else p)
        assert got[row, cols[3]] == (max(p + qf, 0) if cleared[1] else p)
        assert got[row, cols[3] + 1] == (0 if cleared[1] else 3)
    # a confirmed cell guards what lies behind it: nothing past it is cleared, nor the cell itself
    model = SensorModel(free_range=0.6, clear_range=math.inf)
    q = np.zeros(g.shape, dtype=np.int8)
    q[row, cols[2]] = q[row, cols[3]] = 30
    R.beam_map_update(q, g.geometry, np.zeros(3), beam, 1.4, arrays(model.vector(), MODE_MAP_ONLY))
    assert q[row, cols[2]] == q[row, cols[3]] == 30


def test_an_off_axis_nearest_wall_makes_a_long_echo_likelier_and_its_hit_less():
    """w_oblique: z* at the cone's edge (a flat wall met at a steep incidence) keeps 1 - w_oblique of its hit, and
    the rest goes to the long echo; on the axis nothing changes. Kernel and reference agree."""
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=math.radians(30), max_range=2.0)], NOISE)[0]
    r0, c = g.world_to_cell(0.0, 0.0)[0], g.world_to_cell(0.6, 0.0)[1]
    r_edge = g.world_to_cell(0.0, 0.6 * math.tan(math.radians(14.5)))[0]  # near the edge of the 30° cone at 0.6 m
    out = {}
    for where, row in (("axis", r0), ("edge", r_edge)):
        q = np.zeros(g.shape, dtype=np.int8)
        q[row, c] = 40
        for w in (0.0, 0.8):
            params = SensorModel(w_oblique=w).vector()
            for z in (0.6, 1.2):  # the wall's echo, and a long one
                ll_k, _, _ = K.beam_update(to_tiles(q), g.geometry, np.zeros(3), beam, z, arrays(params))
                ll_r = R.beam_log_likelihood(q, g.geometry, np.zeros(3), beam, z, arrays(params))
                assert ll_k == pytest.approx(ll_r, abs=1e-12)
                out[where, w, z] = ll_k
    # the "axis" cell's centre lies half a cell off the axis: u = 0.06, g = 0.997
    assert out["axis", 0.8, 0.6] == pytest.approx(out["axis", 0.0, 0.6], abs=0.01)
    assert out["axis", 0.8, 1.2] == pytest.approx(out["axis", 0.0, 1.2], abs=0.01)
    assert out["edge", 0.8, 0.6] < out["edge", 0.0, 0.6]
    assert out["edge", 0.8, 1.2] > out["edge", 0.0, 1.2] + 0.3
    with pytest.raises(ValueError, match="w_oblique"):
        SensorModel(w_oblique=1.5)


def _wall_map(g, p0, p1, q=40):
    """A map with the segment p0-p1 drawn as occupied cells (q), the rest unknown."""
    m = np.zeros(g.shape, dtype=np.int8)
    t = np.linspace(0.0, 1.0, 400)
    r, c = g.world_to_cell(p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1]))
    m[r, c] = q
    return m


def test_faces_reads_the_walls_direction_off_the_map_like_the_reference():
    """faces: a cell of a straight wall faces a sensor whose ray meets it within face_angle of the wall's normal; a
    corner's cell faces every way; a lone cell too (no direction to read). Kernel and reference agree."""
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    q_min = 20
    cos2 = math.cos(2 * math.radians(20))
    wall = _wall_map(g, (-1.0, 0.5), (1.0, 0.5))  # horizontal: its normal is the y axis
    corner = wall.copy() | _wall_map(g, (0.5, 0.5), (0.5, 1.2))
    lone = np.zeros(g.shape, dtype=np.int8)
    lone[g.world_to_cell(0.3, 0.5)] = 40

    def both(m, x):
        i, j = (int(v) for v in g.world_to_cell(x, 0.5))
        dx, dy = g.x0 + (j + 0.5) * g.res, g.y0 + (i + 0.5) * g.res  # the sensor at the origin
        k = K.faces(to_tiles(m), g.geometry, i, j, dx, dy, q_min, cos2)
        assert k == R.faces(m, i, j, dx, dy, q_min, cos2)
        return k
    assert both(wall, 0.0) and both(wall, 0.1)  # incidence 0° and 11°
    assert not both(wall, 0.3) and not both(wall, -0.5)  # 31° and 45°
    assert both(corner, 0.5)  # the corner cell: an L in the window, no one direction
    assert both(lone, 0.3)
    # many cells of a few walls at every slant, seen from random sensor positions, on a square and an oblong grid
    rng = np.random.default_rng(4)
    for g in (g, GridSpec.from_extent(-1.5, -0.9, 1.5, 1.4, 0.02)):
        m = np.zeros(g.shape, dtype=np.int8)
        for _ in range(6):
            a, b = rng.uniform(-0.9, 0.9, 2), rng.uniform(-0.9, 0.9, 2)
            m |= _wall_map(g, a, b, int(rng.integers(10, 60)))
        tiles = to_tiles(m)
        ii, jj = np.nonzero(m >= q_min)
        n_true = 0
        for i, j in zip(ii[::7], jj[::7]):
            sx, sy = rng.uniform(-1.0, 1.0, 2)
            dx, dy = g.x0 + (j + 0.5) * g.res - sx, g.y0 + (i + 0.5) * g.res - sy
            k = K.faces(tiles, g.geometry, int(i), int(j), dx, dy, q_min, cos2)
            assert k == R.faces(m, int(i), int(j), dx, dy, q_min, cos2)
            n_true += k
        assert 0 < n_true < len(ii[::7])


def test_a_wall_at_a_slant_in_the_cone_does_not_make_a_facing_walls_echo_unlikely():
    """face_angle: a wall crossing the cone at a slant is nearer than a facing wall behind it; the reading of the
    facing wall is then far likelier with the facing term than without, and the slanted wall's own range (which
    a smooth wall at that slant would not send) less. Kernel and reference agree, on the map before the beam."""
    g = GridSpec.around(0.0, 0.0, 3.0, 0.02)
    beam = beam_array([NS(x=0.0, y=0.0, angle=0.0, cone=math.radians(30), max_range=2.0)], NOISE)[0]
    q = _wall_map(g, (1.0, -0.6), (1.0, 0.6), 60)  # facing the beam at 1 m
    q |= _wall_map(g, (0.45, 0.12), (0.95, 0.4), 60)  # at 30° to the axis, across the cone's upper edge
    out = {}
    for face in (0.0, math.radians(20)):
        params = SensorModel(face_angle=face, w_face=0.8).vector()
        for z in (1.0, 0.5):
            tiles = to_tiles(q)
            ll_k, _, _ = K.beam_update(tiles, g.geometry, np.zeros(3), beam, z, arrays(params))
            ll_r = R.beam_log_likelihood(q, g.geometry, np.zeros(3), beam, z, arrays(params))
            assert ll_k == pytest.approx(ll_r, abs=1e-12)
            out[face > 0, z] = ll_k
    assert out[True, 1.0] > out[False, 1.0] + 1.0
    assert out[True, 0.5] < out[False, 0.5]
    params = SensorModel(face_angle=math.radians(20)).vector()
    z_face = K._cone_nearest_facing(to_tiles(q), g.geometry, 0.0, 0.0, 1.0, 0.0, beam[B_TAN_HALF], 1.9,
                                    int(params[P_Q_CONFIRMED]), params[P_FACE_COS2])
    assert z_face == pytest.approx(1.0, abs=0.02)
    assert z_face == R.cone_nearest_facing(q, g.geometry, np.zeros(3), beam, 1.9, params[P_Q_CONFIRMED],
                                           params[P_FACE_COS2])
    with pytest.raises(ValueError, match="face_angle"):
        SensorModel(face_angle=-0.1)
