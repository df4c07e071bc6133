"""FastSLAM as a whole: numba against the reference filter, determinism, frames, resampling, bad input."""
import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from isas_crawler.calibration import SONAR_BEAMS, SonarNoise
from isas_crawler.slam import Contact, FastSLAM, GridSpec, Sensor
from isas_crawler.slam.sensor_model import SensorModel

NOISE = SonarNoise(0.003, 0.01)
COV = np.diag([0.003 ** 2, 0.002 ** 2, 0.012 ** 2])
FORWARD = ((0.03, 0.0, 0.0), COV)
BACKWARD = ((-0.03, 0.0, 0.0), COV)
TURN = ((0.0, 0.0, 0.3), np.diag([0.003 ** 2, 0.003 ** 2, 0.03 ** 2]))
BOX = [((0.0, 0.0), (1.6, 0.0)), ((1.6, 0.0), (1.6, 1.2)), ((1.6, 1.2), (0.0, 1.2)), ((0.0, 1.2), (0.0, 0.0)),
       ((0.74, 0.54), (0.86, 0.54)), ((0.86, 0.54), (0.86, 0.66))]


def scans(n, seed=0, shuttle=False):
    """A synthetic walk with cone ranges to BOX: forward along x with a turn every 8 steps, or (shuttle) 15 steps
    forward and 15 back, again and again, so that it revisits what it mapped."""
    from isas_crawler.sim import cast_cone, scene_from_dict
    scene = scene_from_dict({"walls": [[list(a), list(b)] for a, b in BOX]})
    rng = np.random.default_rng(seed)
    pose = np.array([0.5, 0.3, 0.0])
    out = []
    for k in range(n):
        if shuttle:
            motion = FORWARD if (k // 15) % 2 == 0 else BACKWARD
        else:
            motion = TURN if k % 8 == 7 else FORWARD
        d = np.asarray(motion[0]) + rng.multivariate_normal(np.zeros(3), motion[1])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = np.array([pose[0] + c * d[0] - s * d[1], pose[1] + s * d[0] + c * d[1], pose[2] + d[2]])
        z = [cast_cone(scene, pose, b) for b in SONAR_BEAMS]
        out.append((motion, [None if r is None else r + rng.normal(0, NOISE.sigma(r)) for r in z], pose))
    return out


def make(n=30, seed=3, sensor=None, **kw):
    sensor = sensor or {}
    kw.setdefault("grid", GridSpec.from_extent(-0.2, -0.2, 1.8, 1.4, 0.02))
    return FastSLAM(n, sensor=Sensor(SONAR_BEAMS, NOISE, **sensor), start=(0.5, 0.3, 0.0), seed=seed, **kw)


def run(slam, walk):
    slam.update(walk[0][1])
    for motion, z, _ in walk[1:]:
        slam.step(motion, z)
    return slam


@pytest.mark.parametrize("likelihood, body_radius", [("sonar", None), ("heuristic", None), ("sonar", 0.07)])
def test_numba_filter_equals_reference_filter(likelihood, body_radius):
    walk = scans(12)
    contact = Contact(body_radius) if body_radius else None
    a = run(make(12, sensor={"likelihood": likelihood}, contact=contact), walk)
    b = run(make(12, sensor={"likelihood": likelihood}, contact=contact, backend="reference"), walk)
    assert a.n_stopped == b.n_stopped
    assert a.n_resamples == b.n_resamples and (likelihood == "heuristic" or a.n_resamples > 0)
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-12)
    np.testing.assert_allclose(a.log_weights, b.log_weights, atol=1e-9)
    for k in range(a.n):
        assert np.array_equal(a.log_odds(k), b.log_odds(k))
    assert a.best_index == b.best_index
    np.testing.assert_allclose(a.best_path, b.best_path, atol=1e-12)


def test_same_seed_same_run_other_seed_other_run():
    walk = scans(10)
    a, b, c = run(make(seed=5), walk), run(make(seed=5), walk), run(make(seed=6), walk)
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.maps, b.maps)
    assert np.array_equal(a.log_weights, b.log_weights) and a.best_index == b.best_index
    assert not np.array_equal(a.poses, c.poses)


def test_map_lands_where_the_beam_points_in_the_world_frame():
    """Body x forward, y left, theta CCW: at theta = 90 degrees the front sonar looks along +y, the left one
    along -x; the cone's echo goes in at the measured range from the sensor's mounting point."""
    g = GridSpec.from_extent(0.0, 0.0, 2.0, 2.0, 0.02)
    s = FastSLAM(1, sensor=Sensor(SONAR_BEAMS, NOISE, model=SensorModel(noecho_free_range=0.6)), grid=g,
                 start=(1.0, 0.5, math.pi / 2))
    s.update([0.5, 0.4, None, None])
    m = s.best_map()

    def at(x, y):
        r, c = g.world_to_cell(x, y)
        return m[r, c]
    front, left = SONAR_BEAMS[0], SONAR_BEAMS[1]
    assert at(1.0, 0.5 + front.x + 0.5) == 1 and at(1.0, 0.5 + front.x + 0.25) == 0
    assert at(1.0 + left.y * -1 - 0.4, 0.5) == 1 and at(1.0 - left.y - 0.2, 0.5) == 0
    assert at(1.0, 0.5 + front.x + 0.6) == -1  # beyond the echo: unknown
    # the right sonar (body -y) looks along +x here; no echo carves free space up to noecho_free_range only
    assert at(1.05 + 0.4, 0.5) == 0 and at(1.05 + s.model.noecho_free_range + 0.1, 0.5) == -1
    np.testing.assert_allclose(s.best_pose, [1.0, 0.5, math.pi / 2])


def test_effective_sample_size_and_resampling():
    s = make(200)
    walk = scans(16)
    s.update(walk[0][1])
    seen_resample = False
    for motion, z, _ in walk[1:]:
        before = s.n_resamples
        neff = s.step(motion, z)
        assert 1.0 / s.n - 1e-12 <= neff <= 1.0 + 1e-12
        if s.n_resamples > before:
            seen_resample = True
            assert neff < 0.5 and np.all(s.log_weights == 0.0)  # weights reset to 1/N
            assert np.allclose(s.weights, 1.0 / s.n)
        else:
            assert neff >= 0.5
    assert seen_resample
    assert s.best_path.shape == (s.n_updates + 1, 3)
    np.testing.assert_allclose(s.best_path[-1], s.best_pose)


def test_ess_floor_tempers_a_scan_that_would_collapse_the_set():
    walk = scans(16)
    plain, tempered = make(200), make(200, ess_floor=0.45)
    plain.update(walk[0][1])
    tempered.update(walk[0][1])
    betas = []
    for motion, z, _ in walk[1:]:
        lw = tempered.log_weights.copy()
        tempered.predict(motion)
        tempered.update(z)
        betas.append(tempered.beta)
        if tempered.beta < 1.0:  # tempered to the floor: the weights of that scan, before any resampling
            a = lw + tempered.beta * tempered._loglik
            w = np.exp(a - a.max())
            assert w.sum() ** 2 / (tempered.n * (w @ w)) == pytest.approx(0.45, abs=1e-3)
            assert tempered.neff == pytest.approx(0.45, abs=1e-3) and np.all(tempered.log_weights == 0.0)
        else:
            assert tempered.neff >= 0.45 - 1e-12
        plain.step(motion, z)
    assert min(betas) < 1.0 and max(betas) == 1.0  # some scans at full weight, some tempered
    assert plain.beta == 1.0  # no floor: every scan at full weight
    for bad in (0.0, 0.5, -0.2, math.nan):
        with pytest.raises(ValueError, match="ess_floor"):
            make(10, ess_floor=bad)


def test_filter_tracks_better_than_odometry():
    """Walking back and forth over what it mapped, the filter's worst error stays well under odometry's."""
    walk = scans(60, seed=3, shuttle=True)

    def errors(n):
        s = make(n, seed=1)
        s.update(walk[0][1])
        out = []
        for motion, z, truth in walk[1:]:
            s.step(motion, z)
            out.append(math.hypot(*(s.best_pose[:2] - truth[:2])))
        return np.array(out)
    e_slam, e_odo = errors(200), errors(1)
    assert e_slam.max() < 0.06 and e_slam.max() < 0.75 * e_odo.max(), (e_slam.max(), e_odo.max())


def test_unknown_heading_spreads_the_prior_and_mean_pose():
    s = make(2000, unknown_heading=math.radians(10))
    th = s.poses[:, 2]
    assert th.min() >= -math.radians(10) and th.max() <= math.radians(10) and np.ptp(th) > math.radians(19)
    assert abs(s.mean_pose[2]) < math.radians(1)
    np.testing.assert_allclose(make(5).mean_pose, [0.5, 0.3, 0.0])


def test_bad_input_is_refused_and_loses_nothing():
    s = make(10)
    walk = scans(3)
    s.update(walk[0][1])
    maps, poses, lw = s.maps.copy(), s.poses.copy(), s.log_weights.copy()
    with pytest.raises(ValueError, match="readings for 4 beams"):
        s.update([0.5, 0.5])
    with pytest.raises(ValueError, match="finite and >= 0"):
        s.update([0.5, -1.0, 0.3, None])
    with pytest.raises(ValueError, match="positive semi-definite"):
        s.predict(((0.03, 0, 0), -np.eye(3)))
    with pytest.raises(ValueError, match="3 finite values"):
        s.predict(((0.03, 0), np.eye(3)))
    with pytest.raises(ValueError, match="unknown motion profile"):
        s.predict("moonwalk")
    with pytest.raises(ValueError, match="readings for 4 beams"):
        s.step(FORWARD, [0.5])  # checked before the prediction moves anything
    assert np.array_equal(maps, s.maps) and np.array_equal(poses, s.poses) and np.array_equal(lw, s.log_weights)
    with pytest.raises(ValueError):
        FastSLAM(0, sensor=Sensor(SONAR_BEAMS, NOISE))
    with pytest.raises(ValueError, match="likelihood"):
        FastSLAM(3, sensor=Sensor(SONAR_BEAMS, NOISE, likelihood="magic"))
    with pytest.raises(ValueError, match="no noise model"):
        FastSLAM(3, sensor=Sensor(SONAR_BEAMS))
    with pytest.raises(ValueError, match="cone"):
        FastSLAM(3, sensor=Sensor([NS(x=0, y=0, angle=0, cone=3.0, max_range=1.0)], NOISE))
    with pytest.raises(ValueError, match="no beams"):
        FastSLAM(3).update([1.0])


def test_readings_objects_and_calibration_profiles():
    """SonarReading-like objects (value, else mean) and profile names from a calibration."""
    from isas_crawler.calibration import default_calibration
    cal = default_calibration()
    s = FastSLAM(5, cal, seed=1)
    z = [NS(value=0.4, mean=0.41), NS(value=None, mean=None), NS(mean=0.8), 0.3]
    s.update(z)
    s.step("forward", z)
    assert s.n_updates == 2 and np.all(np.isfinite(s.poses))


def test_condition_on_turn_is_the_kalman_update_of_the_heading_change():
    from isas_crawler.slam.fastslam import condition_on_turn

    cov = np.array([[4e-6, 0.0, 2e-5], [0.0, 9e-6, 0.0], [2e-5, 0.0, 5e-4]])
    mean, post = condition_on_turn((0.03, 0.0, 0.0), cov, 0.02, 0.005)
    s = 5e-4 + 0.005 ** 2
    assert mean[2] == pytest.approx(0.02 * 5e-4 / s) and mean[0] == pytest.approx(0.03 + 0.02 * 2e-5 / s)
    assert mean[1] == 0.0 and post[1, 1] == pytest.approx(9e-6)
    assert post[2, 2] == pytest.approx(1 / (1 / 5e-4 + 1 / 0.005 ** 2))
    assert np.all(np.linalg.eigvalsh(post) > 0) and np.allclose(post, post.T)
    same, exact = condition_on_turn((0.0, 0.0, 0.3), np.diag([1e-6, 1e-6, 0.0]), 0.5, 0.0)  # nothing to update
    assert np.array_equal(same, [0.0, 0.0, 0.3]) and np.array_equal(exact, np.diag([1e-6, 1e-6, 0.0]))


def test_gyro_states_read_each_turn_through_each_particles_own_errors():
    from isas_crawler.motion_model import GyroResidual
    gm = GyroResidual(scale_sigma=0.02, rate_sigma=math.radians(0.05), rate_walk=0.0)
    s = FastSLAM(4000, sensor=Sensor(SONAR_BEAMS, NOISE), seed=4, gyro=gm)
    assert s.gyro_scale.std() == pytest.approx(0.02, rel=0.05)
    assert s.gyro_rate.std() == pytest.approx(math.radians(0.05), rel=0.05)
    s.predict(TURN, turn=0.25, turn_sigma=1e-4, duration=4.0)
    read = (0.25 - s.gyro_rate * 4.0) / (1.0 + s.gyro_scale)  # what each particle's gyro says it turned
    np.testing.assert_allclose(s.poses[:, 2], read, atol=6e-4)  # turn_sigma 1e-4 against the step's 0.03
    assert np.corrcoef(s.poses[:, 2], -s.gyro_scale)[0, 1] > 0.75  # 0.82: the scale 0.005 rad, the rate 0.0035
    # resampling: each copy's states are drawn around its parent's (Liu-West), keeping the weighted mean and spread
    s.log_weights[:] = -np.arange(s.n) * 2e-3
    w = s.weights
    mean, sd = w @ s.gyro_scale, math.sqrt(w @ (s.gyro_scale - w @ s.gyro_scale) ** 2)
    parent_scale = s.gyro_scale.copy()
    parent = s._resample(w)
    assert s.gyro_scale.mean() == pytest.approx(mean, abs=0.1 * sd) and s.gyro_scale.std() == pytest.approx(sd, rel=0.1)
    assert len(np.unique(s.gyro_scale)) == s.n  # no copies: the genealogy did not collapse them
    from isas_crawler.slam.fastslam import STATE_SHRINK_H
    a = math.sqrt(1 - STATE_SHRINK_H ** 2)  # near the parent: within a few h sd of a x + (1 - a) mean
    assert np.all(np.abs(s.gyro_scale - (a * parent_scale[parent] + (1 - a) * mean)) < 5 * STATE_SHRINK_H * sd)
    # a rate walk spreads the rates with the movement's time; no duration: no rate error, no walk
    w = FastSLAM(2000, sensor=Sensor(SONAR_BEAMS, NOISE), seed=5,
                 gyro=GyroResidual(scale_sigma=0.0, rate_sigma=0.0, rate_walk=math.radians(0.01)))
    w.predict(TURN, turn=0.25, turn_sigma=1e-4)
    assert np.all(w.gyro_rate == 0.0)
    w.predict(TURN, turn=0.25, turn_sigma=1e-4, duration=9.0)
    assert w.gyro_rate.std() == pytest.approx(math.radians(0.01) * 3.0, rel=0.06)
    before = w.poses.copy()
    for bad in (-1.0, math.nan):
        with pytest.raises(ValueError, match="duration"):
            w.predict(TURN, turn=0.1, duration=bad)
    assert np.array_equal(before, w.poses)
    for field in ("scale_sigma", "rate_sigma", "rate_walk", "white_sigma"):
        with pytest.raises(ValueError, match=field):
            GyroResidual(**{field: -0.01})
    with pytest.raises(ValueError, match="scale_sigma"):
        GyroResidual(scale_sigma=0.5)


def test_gait_states_scale_and_drift_each_particles_step():
    from isas_crawler.motion_model import GaitResidual
    gm = GaitResidual(scale_sigma=0.05, side_sigma=0.04, scale_walk=0.0, side_walk=0.0)
    s = FastSLAM(4000, sensor=Sensor(SONAR_BEAMS, NOISE), seed=6, gait=gm)
    assert s.gait_scale.std() == pytest.approx(0.05, rel=0.05) and s.gait_side.std() == pytest.approx(0.04, rel=0.05)
    exact = ((0.03, 0.01, 0.0), np.zeros((3, 3)))  # noise-free (cholesky_psd: ~1e-9): the states alone spread them
    s.predict(exact)
    dist = math.hypot(0.03, 0.01)
    np.testing.assert_allclose(s.poses[:, 0], 0.03 * (1 + s.gait_scale), atol=1e-7)
    np.testing.assert_allclose(s.poses[:, 1], 0.01 * (1 + s.gait_scale) + s.gait_side * dist, atol=1e-7)
    np.testing.assert_allclose(s.poses[:, 2], 0.0, atol=1e-7)
    s.predict(((0.0, 0.0, 0.2), np.zeros((3, 3))))  # a turn in place: no stride, no drift
    np.testing.assert_allclose(s.poses[:, :2], np.column_stack([0.03 * (1 + s.gait_scale),
                                                                0.01 * (1 + s.gait_scale) + s.gait_side * dist]),
                               atol=1e-7)
    s.log_weights[:] = -np.arange(s.n) * 2e-3
    parent_x = s.poses[:, 0].copy()
    parent = s._resample(s.weights)  # the states travel with their particles, jittered (Liu-West)
    from isas_crawler.slam.fastslam import STATE_SHRINK_H
    assert np.corrcoef(s.gait_scale, parent_x[parent])[0, 1] > 0.9 and len(np.unique(s.gait_scale)) == s.n
    assert s.gait_side.std() == pytest.approx(0.04, rel=0.15)
    assert STATE_SHRINK_H < 0.5
    w = FastSLAM(2000, sensor=Sensor(SONAR_BEAMS, NOISE), seed=7,
                 gait=GaitResidual(scale_sigma=0.0, side_sigma=0.0, scale_walk=0.01, side_walk=0.02))
    w.predict(((0.04, 0.0, 0.0), np.zeros((3, 3))))  # the walks: per √metre walked
    assert w.gait_scale.std() == pytest.approx(0.01 * 0.2, rel=0.06)
    assert w.gait_side.std() == pytest.approx(0.02 * 0.2, rel=0.06)
    for field in ("scale_sigma", "side_sigma", "scale_walk", "side_walk"):
        with pytest.raises(ValueError, match=field):
            GaitResidual(**{field: math.nan})


def test_predict_with_a_measured_turn_samples_the_conditioned_step():
    s = FastSLAM(20000, sensor=Sensor(SONAR_BEAMS, NOISE), seed=4)
    s.predict(TURN, turn=0.25, turn_sigma=0.01)
    th = s.poses[:, 2]
    var_post = 1 / (1 / 0.03 ** 2 + 1 / 0.01 ** 2)
    assert th.mean() == pytest.approx(0.3 + var_post / 0.01 ** 2 * (0.25 - 0.3), abs=4e-4)
    assert th.std() == pytest.approx(math.sqrt(var_post), rel=0.03)
    assert s.poses[:, 0].std() == pytest.approx(0.003, rel=0.03)  # translation uncorrelated: unchanged
    before = s.poses.copy()
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="turn"):
            s.predict(TURN, turn=bad)
    with pytest.raises(ValueError, match="turn_sigma"):
        s.step(TURN, [0.5, 0.5, 0.5, 0.5], turn=0.1, turn_sigma=-0.1)
    assert np.array_equal(before, s.poses)
