"""Calibration fits on data with known answers."""
import math

import numpy as np
import pytest

from isas_crawler import calibrate, calibration, kinematics


def test_fit_sonar_noise_recovers_the_model():
    truth = calibration.SonarNoise(0.004, 0.012)
    rng = np.random.default_rng(5)
    readings = {d: list(truth.sample(np.full(400, d), rng)) for d in (0.1, 0.4, 0.8, 1.2, 1.6)}
    readings[1.9] = [None] * 300 + [1.9] * 100  # mostly no echo near the range limit: not used for the fit
    table = calibrate.sonar_table(readings)
    assert [r["distance"] for r in table] == [0.1, 0.4, 0.8, 1.2, 1.6, 1.9]
    assert all(abs(r["bias"]) < 0.005 for r in table[:5])
    fit = calibrate.fit_sonar_noise(table)
    assert fit.sigma0 == pytest.approx(truth.sigma0, abs=0.0015) and fit.k == pytest.approx(truth.k, rel=0.15)
    with pytest.raises(calibrate.CalibrationError):
        calibrate.fit_sonar_noise(calibrate.sonar_table({0.5: [0.5, 0.51, 0.49]}))


def test_fit_keeps_parameters_non_negative():
    table = [{"distance": d, "std": s, "echo": 10, "n": 10} for d, s in ((0.1, 0.0), (1.0, 0.02), (2.0, 0.04))]
    fit = calibrate.fit_sonar_noise(table)
    assert fit.sigma0 >= 0 and fit.k > 0
    flat = [{"distance": d, "std": s, "echo": 10, "n": 10} for d, s in ((0.1, 0.02), (1.0, 0.01))]
    assert calibrate.fit_sonar_noise(flat).k == 0


def test_body_step_inverts_compose():
    rng = np.random.default_rng(0)
    for _ in range(100):
        pose, step = rng.normal(size=3), rng.normal(size=3) * [0.1, 0.1, 0.5]
        assert calibrate.body_step(pose, kinematics.compose(pose, step)) == pytest.approx(step)


def test_fit_gait_mean_and_covariance():
    rng = np.random.default_rng(9)
    cov = np.array([[4e-6, 1e-6, 0], [1e-6, 9e-6, 0], [0, 0, 4e-4]])
    steps = rng.multivariate_normal([0.03, 0.0, 0.01], cov, size=4000)
    (mean, fitted), = calibrate.fit_gait({"forward": steps}).values()
    assert mean == pytest.approx([0.03, 0.0, 0.01], abs=1e-3)
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(np.array(fitted) - cov) <= 5 * np.outer(sd, sd) / np.sqrt(len(steps)))
    cal = calibrate.with_gait(calibration.load_calibration(), calibrate.fit_gait({"forward": steps}))
    assert cal.profiles["forward"].move == (-60, 0, 0, 0, 100, 1) and cal.profiles["forward"].mean == mean
    with pytest.raises(calibrate.CalibrationInputError, match="unknown profile"):
        calibrate.fit_gait({"hop": steps})
    assert math.isfinite(fitted[2][2])


def _series(scale, rate, turns, rng, read_sigma=calibrate.HEADING_READ_SIGMA, move_sigma=math.radians(0.1)):
    """Synthetic gyro series: each true turn through the scale, plus the zero rate left over its span, plus the
    movements' own errors; the operator's reading off by read_sigma twice."""
    out = []
    for k, t in enumerate(turns):
        moves = int(abs(t) / 0.3)
        secs = 4.3 * moves
        gyro = (1 + scale) * t + rate * secs + move_sigma * math.sqrt(moves) * rng.standard_normal()
        read = t + read_sigma * math.sqrt(2) * rng.standard_normal()
        out.append(calibrate.GyroSeries("turn_left" if t > 0 else "turn_right", moves, secs, gyro, read))
    return out


def test_fit_gyro_recovers_the_scale_and_the_zero_rate_left():
    rng = np.random.default_rng(4)
    errors = []
    for _ in range(200):
        s = _series(0.021, math.radians(0.004), [4 * math.pi, -4 * math.pi] * 2, rng)
        fit = calibrate.fit_gyro(s)
        errors.append((fit.scale - 0.021) / fit.scale_sigma)
        assert fit.series == 4 and fit.chi2 is not None
    errors = np.array(errors)
    # the standard error is honest: the errors over it are about N(0, 1) (scaled up only when chi² > 1)
    assert abs(errors.mean()) < 0.25 and 0.6 < errors.std() < 1.3
    assert fit.scale_sigma < 0.001 and abs(math.degrees(fit.rate) - 0.004) < 5 * math.degrees(fit.rate_sigma)
    one_way = calibrate.fit_gyro(_series(-0.01, 0.0, [4 * math.pi] * 2, rng))
    assert one_way.rate == 0.0 and one_way.scale == pytest.approx(-0.01, abs=5 * one_way.scale_sigma)
    with pytest.raises(calibrate.CalibrationError, match="no series"):
        calibrate.fit_gyro([])
    with pytest.raises(calibrate.CalibrationError, match="half a turn"):
        calibrate.fit_gyro(_series(0.0, 0.0, [1.0], rng))


def test_the_gyro_scale_in_the_calibration_file(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text(calibration.DEFAULT_CALIBRATION.read_text())
    cal = calibration.load_calibration(path)
    assert not cal.gyro.calibrated and cal.gyro.scale == 0.0
    assert cal.gyro.scale_sigma == calibration.GYRO_SCALE_TOLERANCE  # uncalibrated: the datasheet's tolerance
    fit = calibrate.GyroFit(-0.0123, 0.0007, 0.0, 0.0, 4, 0.8)
    calibration.save_calibration(calibrate.with_gyro(cal, fit), path)
    back = calibration.load_calibration(path)
    assert back.gyro == calibration.GyroCalibration(-0.0123, 0.0007) and back.gyro.calibrated
    assert back.profiles == cal.profiles
    calibration.save_calibration(cal, path)  # an uncalibrated gyro leaves no key behind
    assert "gyro" not in path.read_text()
    for bad in ('"gyro": 3', '"gyro": {"scale": 0.5}', '"gyro": {"scale": "x"}', '"gyro": {"tilt": 1}'):
        path.write_text(calibration.DEFAULT_CALIBRATION.read_text().replace('"version": 1', '"version": 1, ' + bad))
        with pytest.raises(calibration.CalibrationError, match="gyro"):
            calibration.load_calibration(path)


def test_gyro_zero_reads_turns_through_the_calibrated_scale():
    from isas_crawler.motion_model import GyroZero
    zero = GyroZero(scale=0.02)
    for _ in range(10):
        zero.rest(math.radians(0.5))
    summed = 1.02 * 0.3 + math.radians(0.5) * GyroZero.summed_seconds(4.0)
    assert zero.correct(summed, 4.0) == pytest.approx(0.3)
    cal = calibrate.with_gyro(calibration.load_calibration(), calibrate.GyroFit(0.02, 0.001, 0.0, 0.0, 4, None))
    assert GyroZero.of(cal).scale == 0.02 and GyroZero.of(None).scale == 0.0
    with pytest.raises(ValueError, match="scale"):
        GyroZero(scale=float("nan"))


@pytest.mark.parametrize("seed", [11, 13])
def test_calibrate_gyro_in_the_physical_world_measures_the_parts_scale(seed):
    """The robot of a seed turns in place on a session of its own, read by a simulated operator: the fit finds that
    session's scale within its standard error, and the run's (session 0) within that and the day's change."""
    from isas_crawler.physics import Gyro, GyroErrors, Physics
    from isas_crawler.sim import default_scene_path, load_scene
    cal, fit = calibrate.calibrate_gyro_in_world(load_scene(default_scene_path()), Physics(), seed=seed)
    session = Gyro(GyroErrors(), seed, session=1).scale
    run = Gyro(GyroErrors(), seed).scale
    assert abs(run) > 0.005  # these seeds' parts are off by more than the fit's error
    assert abs(fit.scale - session) < 4 * fit.scale_sigma and fit.scale_sigma < 0.0015
    assert abs(fit.scale - run) < 4 * math.hypot(fit.scale_sigma, GyroErrors().session_scale_sigma)
    assert cal.gyro == calibration.GyroCalibration(fit.scale, fit.scale_sigma)
    _, ideal = calibrate.calibrate_gyro_in_world(load_scene(default_scene_path()), Physics().without("gyro"),
                                                 seed=seed)
    assert abs(ideal.scale) < 4 * ideal.scale_sigma  # the ideal gyro has no scale error to find


def test_gyro_zero_turn_sigma_is_what_the_sdk_knows_of_a_turn():
    from isas_crawler.motion_model import GYRO_TURN_FLOOR, GYRO_TURN_SIGMA, GyroZero
    zero = GyroZero(scale_sigma=0.01)
    assert zero.turn_sigma(0.3, 4.0) == GYRO_TURN_SIGMA  # no reads yet: the assumed figure
    reads = np.random.default_rng(2).normal(0.02, 0.0014, 30)
    for r in reads:
        zero.rest(r)
    window = reads[-zero.window:]
    rate = np.std(window, ddof=1) / math.sqrt(len(window)) * GyroZero.summed_seconds(4.0)
    assert zero.turn_sigma(0.3, 4.0) == pytest.approx(math.sqrt(rate ** 2 + 0.003 ** 2 + GYRO_TURN_FLOOR ** 2))
    assert zero.turn_sigma(-0.3, 4.0) == zero.turn_sigma(0.3, 4.0) > zero.turn_sigma(0.0, 4.0) > GYRO_TURN_FLOOR


def test_calibrated_turns_in_the_physical_world_are_as_good_as_gyro_zero_says():
    """After `crawler calibrate gyro` (its own session), a run's corrected turns are off by about turn_sigma: the
    scale left is the fit's, the zero rate's error what its reads' spread says."""
    from isas_crawler.motion_model import GYRO_REST_READS, GyroZero
    from isas_crawler.physics import Physics
    from isas_crawler.sim import SimCrawler, default_scene_path, load_scene
    scene = load_scene(default_scene_path())
    cal, fit = calibrate.calibrate_gyro_in_world(scene, Physics(), seed=13)
    c = SimCrawler(scene, seed=13, calibration=cal)
    raw, zero = GyroZero(), GyroZero.of(cal)
    z, z_raw = [], []
    for k in range(120):
        for _ in range(GYRO_REST_READS):
            r = c.imu()
            zero.rest(r)
            raw.rest(r)
        before = c.true_pose[2]
        result = c.walk(("turn_left", "forward", "turn_right", "turn_left")[k % 4])
        true = (c.true_pose[2] - before + math.pi) % (2 * math.pi) - math.pi
        if math.hypot(*(c.true_pose[:2] - np.array(scene.start[:2]))) > 0.3:
            c.true_pose = scene.start  # keep clear of the walls (an operator carries it back)
        for _ in range(GYRO_REST_READS):
            r = c.imu()
            zero.rest(r)
            raw.rest(r)
        turn = c.imu().turn
        z.append((zero.correct(turn, result.duration) - true) / zero.turn_sigma(true, result.duration))
        z_raw.append((raw.correct(turn, result.duration) - true) / zero.turn_sigma(true, result.duration))
    z, z_raw = np.array(z), np.array(z_raw)
    assert 0.5 < np.sqrt(np.mean(z ** 2)) < 1.3
    # uncalibrated, the part's -2.6 % misreads every 17° turn by 0.45°, four times what the calibrated sigma allows
    assert np.sqrt(np.mean(z_raw ** 2)) > 2
