"""The simulated world: cone casting against hand-computed geometry, scene validation, SimCrawler on a route."""
import json
import math

import numpy as np
import pytest

from isas_crawler import calibration, kinematics, motion_model, runlog, sim
from isas_crawler.calibration import Beam

CONE = math.radians(15)
H = CONE / 2
BEAM = Beam(0.0, 0.0, 0.0, CONE, 2.0)  # at the body origin, facing forward


def scene(*walls):
    return sim.scene_from_dict({"walls": [list(map(list, w)) for w in walls]})


def cast(*walls, pose=(0, 0, 0), beam=BEAM):
    return sim.cast_cone(scene(*walls), pose, beam)


def test_wall_straight_ahead():
    assert cast([[1, -1], [1, 1]]) == pytest.approx(1.0)
    assert cast([[1, -1], [1, 1]], pose=(0.25, 0.1, 0)) == pytest.approx(0.75)


def test_oblique_wall_nearest_point_on_the_cone_edge():
    # line x + y = 1: its foot (0.5, 0.5) is at 45°, outside the cone; the nearest point inside is on the +7.5° edge
    assert cast([[2, -1], [-1, 2]]) == pytest.approx(1 / (math.cos(H) + math.sin(H)))


def test_corners():
    assert cast([[2, -1], [1, 0], [2, 1]]) == pytest.approx(1.0)  # a convex corner pointing at the sensor
    room_corner = [[1, -1], [1, 1], [-1, 1]]  # facing 45° into a concave corner: the edges reach the walls first
    assert cast(room_corner, pose=(0, 0, math.pi / 4)) == pytest.approx(1 / math.cos(math.pi / 4 - H))


def test_parallel_walls():
    # a corridor 0.2 m wide along the beam: the cone edges reach the walls at 0.1 / sin 7.5°
    assert cast([[0, 0.1], [5, 0.1]], [[0, -0.1], [5, -0.1]]) == pytest.approx(0.1 / math.sin(H))
    # a wall lying on the beam's axis: its near end
    assert cast([[0.5, 0], [3, 0]]) == pytest.approx(0.5)


def test_grazing_the_cone_edge():
    edge = [[0.5 * math.cos(-H), 0.5 * math.sin(-H)], [1.5 * math.cos(-H), 1.5 * math.sin(-H)]]
    assert cast(edge) == pytest.approx(0.5)
    just_outside = [[0.5 * math.cos(-H - 1e-3), 0.5 * math.sin(-H - 1e-3)],
                    [1.5 * math.cos(-H - 1e-3), 1.5 * math.sin(-H - 1e-3)]]
    assert cast(just_outside) is None


def test_no_echo_cases():
    assert cast([[2.5, -1], [2.5, 1]]) is None  # beyond max range
    assert cast([[-1, -1], [-1, 1]]) is None  # behind the sensor: the wedge has no back lobe
    assert cast([[1, 0.5], [2, 0.5]]) is None  # beside the cone
    assert sim.cast_cone(sim.scene_from_dict({"walls": []}), (0, 0, 0), BEAM) is None


def test_mounting_offsets_and_rotation():
    walls = [[[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]]  # a 2 m box around the origin
    b = calibration.SONAR_BEAMS
    assert sim.cast_cone(scene(*walls), (0, 0, 0), b[0]) == pytest.approx(1 - b[0].x)
    # facing +y, the right sensor (3) looks along world +x
    assert sim.cast_cone(scene(*walls), (0, 0, math.pi / 2), b[3]) == pytest.approx(1 - abs(b[3].y))
    # facing −x, the back sensor (2) looks along world +x from 0.5 + 0.07
    assert sim.cast_cone(scene(*walls), (0.5, 0, math.pi), b[2]) == pytest.approx(1 - 0.5 - abs(b[2].x))


@pytest.mark.parametrize("d,msg", [
    ([], "expected a JSON object"),
    ({"name": "x"}, "missing 'walls'"),
    ({"walls": {}}, "list of polylines"),
    ({"walls": [[[0, 0]]]}, r"walls\[0\]: a polyline needs at least two"),
    ({"walls": [[[0, 0], [1]]]}, r"walls\[0\]\[1\]: expected \[x, y\]"),
    ({"walls": [[[0, 0], [1, "a"]]]}, r"walls\[0\]\[1\]\[1\]: expected a finite number"),
    ({"walls": [[[0, 0], [1, float("nan")]]]}, "finite"),
    ({"walls": [], "start": [0, 0]}, r"start: expected \[x, y, theta\]"),
    ({"walls": [], "start": [0, 0, True]}, r"start\[2\]"),
    ({"walls": [], "name": 3}, "name: expected a string"),
])
def test_scene_validation_errors(d, msg):
    with pytest.raises(sim.SceneError, match=msg):
        sim.scene_from_dict(d, "s.json")


def test_scene_round_trip_keeps_unknown_keys(tmp_path):
    d = {"name": "t", "walls": [[[0, 0], [1, 0]]], "start": [0.1, 0.2, 0.3], "lights": [{"x": 1}], "note": "kept"}
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    s = sim.load_scene(p)
    assert s.start == (0.1, 0.2, 0.3) and s.extra == {"lights": [{"x": 1}], "note": "kept"}
    sim.save_scene(s, tmp_path / "t.json")
    assert json.loads((tmp_path / "t.json").read_text()) == d
    (tmp_path / "bad.json").write_text("{\n  oops")
    with pytest.raises(sim.SceneError, match="not JSON"):
        sim.load_scene(tmp_path / "bad.json")
    assert sim.scene_from_dict({"walls": []}).start == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("name", ["table", "corridor", "room", "slanted", "gap", "alcove"])
def test_shipped_scenes_load(name):
    s = sim.load_scene(sim.SCENES_DIR / f"{name}.json")
    assert s.name == name and len(s.segments) >= 4


def test_default_scene_sonars_see_walls_everywhere_on_the_route():
    s = sim.load_scene(sim.default_scene_path())
    x0, y0, x1, y1 = s.bounds()
    assert 1.5 <= x1 - x0 <= 1.7 and 1.1 <= y1 - y0 <= 1.3
    route = sim.load_route(sim.SCENES_DIR / "table.route.json")
    assert 90 <= len(route) <= 120 and set(route) == set(calibration.PROFILE_NAMES)
    cal = calibration.load_calibration()
    pose = np.array(s.start)
    for m in route:
        pose = kinematics.compose(pose, cal.profiles[m].mean)
        assert all(r is not None for r in sim.true_ranges(s, pose, cal.beams))
        assert min(r for r in sim.true_ranges(s, pose, cal.beams)) > 0.05  # keeps clear of the walls


def test_sim_crawler_walks_the_route_and_scans_match_geometry(tmp_path):
    # the ideal world (physics.Physics.ideal()): its readings are the cone cast plus the calibration's noise
    from isas_crawler.physics import Physics
    s = sim.load_scene(sim.default_scene_path())
    route = sim.load_route(sim.SCENES_DIR / "table.route.json")
    log = tmp_path / "run.jsonl"
    c = sim.SimCrawler(s, seed=11, log=log, physics=Physics.ideal())
    noise = c.calibration.sonar_noise
    worst = 0.0
    for m in route:
        getattr(c, m)()
        truth = c.true_ranges()
        for reading, r in zip(c.scan(), truth):
            assert reading.no_echo == (r is None)
            if r is not None:
                # mean of 10 readings: within 4 standard errors of the noise model (plus mm rounding)
                z = abs(reading.value - r) / (noise.sigma(r) / math.sqrt(10) + 0.0005)
                worst = max(worst, z)
                assert len(reading.raw) == 10
    assert worst < 4.5
    assert c.true_path.shape == (len(route) + 1, 3)
    c.close()
    recs = runlog.read_runlog(log)
    kinds = {r["type"] for r in recs}
    assert {"start", "command", "reply", "reading", "scan", "motion", "pose"} <= kinds
    steps = runlog.steps(recs)
    assert [st["motion"] for st in steps] == route
    assert steps[-1]["true_pose"] == pytest.approx(c.true_pose.tolist())


def test_sim_crawler_is_reproducible_and_noisy():
    from isas_crawler.physics import Physics
    s = sim.load_scene(sim.default_scene_path())
    paths = []
    for seed in (5, 5, 6):
        c = sim.SimCrawler(s, seed=seed, physics=Physics.ideal())
        for _ in range(5):
            c.forward()
            c.step_right()
        paths.append(c.true_path)
    assert np.array_equal(paths[0], paths[1]) and not np.array_equal(paths[0], paths[2])
    ideal = kinematics.compose(np.array(s.start), [0.15, -0.12, 0])
    assert np.hypot(*(paths[0][-1, :2] - ideal[:2])) < 0.1


def test_sim_crawler_raw_commands_and_queue():
    c = sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=1)
    assert c.answer("US,9") == '{"err":4,"name":"out_of_range"}' and c.answer("") == ""
    r = c.call("us/0/3")
    assert r["us"] == 0 and len(r["mm"]) == 3
    c.queue("forward")
    c.queue((0, -60, 60, 0, 100, 1), count=2)
    res = c.execute()
    assert [x.done for x in res] == [1, 2] and not c.queued
    assert len(c.true_path) == 4 and c.true_pose[2] > 0.3
    before = c.true_pose
    assert c.servo(0, 1700) == 1700  # height is 100 % after a MOVE: the big foot is in the air
    assert c.true_pose == pytest.approx(before)
    c.servo(1, c.calibration.servos[1].to_us(0))  # lower it: now it carries the body
    c.servo(0, 1500)  # the big foot moves back 20 %, so the body goes forward 20 % of a stroke
    assert c.true_pose == pytest.approx(kinematics.compose(before, [20 * c.calibration.gait.big_stroke, 0, 0]))
    assert c.status().servo_us[0] == 1500 and c.imu().accel[2] == pytest.approx(9.8, abs=0.2)


def test_move_with_contact_stops_the_disc_at_a_wall():
    segs = scene([(1.0, -1.0), (1.0, 1.0)]).segments
    r = sim.BODY_RADIUS
    free, hit = sim.move_with_contact(segs, (0.0, 0.0, 0.0), (0.5, 0.0, 0.1))
    assert not hit and np.allclose(free, kinematics.compose(np.zeros(3), (0.5, 0.0, 0.1)))
    stopped, hit = sim.move_with_contact(segs, (0.8, 0.0, 0.0), (0.5, 0.0, 0.3))  # would end 0.3 m past the wall
    assert hit and 1.0 - r - sim.CONTACT_STEP <= stopped[0] <= 1.0 - r and stopped[2] == pytest.approx(0.3)
    along, hit = sim.move_with_contact(segs, (1.0 - r, 0.0, math.pi / 2), (0.2, 0.0, 0.0))  # sliding past
    assert not hit and along[1] == pytest.approx(0.2)
    inside = (1.0 - r / 2, 0.0, 0.0)  # closer than the radius already: away is allowed, closer is not
    away, hit = sim.move_with_contact(segs, inside, (-0.1, 0.0, 0.0))
    assert not hit and away[0] == pytest.approx(inside[0] - 0.1)
    closer, hit = sim.move_with_contact(segs, inside, (0.02, 0.0, 0.0))
    assert hit and closer[0] == pytest.approx(inside[0])
    assert sim.move_with_contact(np.zeros((0, 2, 2)), inside, (3.0, 0.0, 0.0))[1] is False
    np.testing.assert_allclose(sim.clearance(segs, [[0.0, 0.0], [1.0, 2.0], [1.5, 0.3]]), [1.0, 1.0, 0.5])


def test_sim_crawler_walking_into_a_wall_stops_there_and_can_turn_and_back_off(tmp_path):
    box = scene([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)])
    box.start = (0.5, 0.5, 0.0)
    log_path = tmp_path / "run.jsonl"
    with runlog.RunLog(log_path) as log:
        c = sim.SimCrawler(box, seed=3, log=log)
        for _ in range(30):  # 0.9 m ahead with 0.43 m of room
            c.forward()
        x_stop = c.true_pose[0]
        assert c.contacts > 5 and 1.0 - sim.BODY_RADIUS - sim.CONTACT_STEP <= x_stop <= 1.0 - sim.BODY_RADIUS
        assert sim.clearance(box.segments, c.true_path[:, :2]).min() >= sim.BODY_RADIUS - 1e-9
        assert c.scan()[0].value == pytest.approx(1.0 - x_stop - 0.07, abs=0.02)  # the front sonar sees the wall
        th = c.true_pose[2]
        c.turn_left()
        assert abs(kinematics.wrap(c.true_pose[2] - th)) > 0.1
        c.backward()
        assert c.true_pose[0] < x_stop
    notes = runlog.read_runlog(log_path, types=("note",))
    assert any("wall stopped" in r["text"] for r in notes)


def test_sim_crawler_measured_turn_is_the_true_turn_plus_gyro_noise_from_its_own_stream():
    from isas_crawler.physics import Physics
    s = sim.load_scene(sim.default_scene_path())
    world = Physics().without("gyro")  # the gyro's offset and scale: the next test
    c = sim.SimCrawler(s, seed=3, physics=world)
    plain = sim.SimCrawler(s, seed=3, gyro_sigma=0.0, physics=world)  # same world stream: the gyro's draws never
    # touch it
    errors = []
    for k in range(400):
        name = ("turn_left", "forward", "turn_right", "backward")[k % 4]
        before = c.true_pose[2]
        c.walk(name)
        plain.walk(name)
        true_turn = (c.true_pose[2] - before + math.pi) % (2 * math.pi) - math.pi
        assert plain.measured_turn == pytest.approx(true_turn, abs=1e-12)
        errors.append(c.measured_turn - true_turn)
    assert np.array_equal(c.true_path, plain.true_path)
    errors = np.array(errors)
    assert abs(errors.mean()) < 4 * motion_model.GYRO_TURN_SIGMA / math.sqrt(len(errors))
    assert errors.std() == pytest.approx(motion_model.GYRO_TURN_SIGMA, rel=0.15)
    again = sim.SimCrawler(s, seed=3)
    again.walk("turn_left")
    first = sim.SimCrawler(s, seed=3)
    first.walk("turn_left")
    assert again.measured_turn == first.measured_turn
    with pytest.raises(ValueError, match="gyro_sigma"):
        sim.SimCrawler(s, seed=1, gyro_sigma=-1.0)


def test_the_physical_gyro_reads_every_movement_off_by_the_runs_offset_and_scale():
    from isas_crawler.limits import IMU_YAW_SETTLE_MS
    from isas_crawler.physics import Gyro, GyroErrors, Physics
    s = sim.load_scene(sim.default_scene_path())
    a, b = Gyro(GyroErrors(), 10), Gyro(GyroErrors(), 10)
    assert (a.offset, a.scale) == (b.offset, b.scale) != (Gyro(GyroErrors(), 11).offset, Gyro(GyroErrors(), 11).scale)
    assert Gyro(None, 10).measure(0.3, 4.0) == 0.3 and Gyro(None, 10).offset == 0.0  # the ideal gyro
    still = Gyro(GyroErrors(offset_walk=0.0), 10)
    assert still.measure(0.3, 4.0) == pytest.approx(0.3 * (1 + still.scale) + 4.0 * still.offset, abs=1e-15)
    quiet = Physics(gyro=GyroErrors(noise_density=0.0))  # the physical world, the part's noise off: the offset alone
    c = sim.SimCrawler(s, seed=10, physics=quiet)
    ideal = sim.SimCrawler(s, seed=10, gyro_sigma=0.0, physics=Physics().without("gyro"))
    assert "gyro" in ideal.physics.describe() and "gyro" not in c.physics.describe()
    for name in ("turn_left", "forward", "turn_left"):
        before = c.true_pose[2]
        offset = c.gyro.offset
        result = c.walk(name)
        ideal.walk(name)
        true_turn = (c.true_pose[2] - before + math.pi) % (2 * math.pi) - math.pi
        summed = result.duration + IMU_YAW_SETTLE_MS / 1000  # the firmware sums past the gait
        assert c.measured_turn == pytest.approx(true_turn * (1 + c.gyro.scale) + 0.5 * (offset + c.gyro.offset)
                                                * summed, abs=1e-12)
        assert abs(c.gyro.offset - offset) < math.radians(0.05)  # it wanders, slowly
        assert ideal.measured_turn == pytest.approx(true_turn, abs=1e-12)
    assert np.array_equal(c.true_path, ideal.true_path)  # the gyro's errors leave the walk alone


def test_the_gyro_scale_switch_and_another_session_of_the_same_part():
    """"gyro_scale" turns the scale error alone off: the offset and every other draw of the run stay; a session
    >= 1 of a seed's part (a calibration) has the part's scale moved by session_scale_sigma and an offset of its
    own, and leaves session 0 (the run) as it was."""
    from isas_crawler.physics import Gyro, GyroErrors, Physics
    s = sim.load_scene(sim.default_scene_path())
    p = Physics().without("gyro_scale")
    assert p.gyro.scale_sigma == 0.0 and p.gyro.offset_sigma == GyroErrors().offset_sigma
    assert p.describe() == "physical without gyro_scale" and Physics().without("gyro").gyro is None
    full, flat = sim.SimCrawler(s, seed=13), sim.SimCrawler(s, seed=13, physics=p)
    assert flat.gyro.scale == 0.0 and flat.gyro.offset == full.gyro.offset and abs(full.gyro.scale) > 0.01
    for name in ("turn_left", "forward"):
        full.walk(name)
        flat.walk(name)
    assert np.array_equal(full.true_path, flat.true_path)
    scales = np.array([Gyro(GyroErrors(), k, session=1).scale - Gyro(GyroErrors(), k).scale for k in range(300)])
    assert scales.std() == pytest.approx(GyroErrors().session_scale_sigma, rel=0.15)
    assert Gyro(GyroErrors(), 5, session=1).offset != Gyro(GyroErrors(), 5).offset
    assert Gyro(GyroErrors(), 5, session=2).scale != Gyro(GyroErrors(), 5, session=1).scale
    assert sim.SimCrawler(s, seed=13, gyro_session=1).gyro.scale == Gyro(GyroErrors(), 13, session=1).scale
    assert Gyro(None, 5, session=1).scale == 0.0


def test_the_physical_gyro_has_the_parts_white_noise_per_sample():
    """MPU-6050 at DLPF_CFG 0: 0.005 °/s/√Hz over 256 Hz is 0.08 °/s a sample; a read at rest shows it around the
    offset, and a movement's sum of samples 10 ms apart has sample_sigma · √(0.01 s · duration) of it."""
    from isas_crawler.limits import IMU_YAW_PERIOD_MS, IMU_YAW_SETTLE_MS
    from isas_crawler.physics import Gyro, GyroErrors, Physics
    assert math.degrees(GyroErrors().sample_sigma) == pytest.approx(0.08, rel=1e-9)
    assert Gyro(None, 1).sample_sigma == 0.0
    s = sim.load_scene(sim.default_scene_path())
    still = Physics(gyro=GyroErrors(offset_walk=0.0))
    c = sim.SimCrawler(s, seed=4, physics=still)
    reads = np.array([c.imu().gyro[2] for _ in range(400)])  # rad/s, from the reply's whole 0.01 °/s
    assert reads.mean() == pytest.approx(c.gyro.offset, abs=4 * GyroErrors().sample_sigma / 20 + 1e-4)
    assert reads.std() == pytest.approx(GyroErrors().sample_sigma, rel=0.15)
    quiet = sim.SimCrawler(s, seed=4, physics=Physics(gyro=GyroErrors(offset_walk=0.0, noise_density=0.0)))
    errors, sigmas = [], []
    for k in range(300):
        name = ("turn_left", "turn_right")[k % 2]
        result = c.walk(name)
        quiet.walk(name)
        errors.append(c.measured_turn - quiet.measured_turn)  # the same walk: the noise alone
        period = IMU_YAW_PERIOD_MS / 1000
        sigmas.append(c.gyro.sample_sigma * math.sqrt(period * (result.duration + IMU_YAW_SETTLE_MS / 1000)))
    assert np.array_equal(c.true_path, quiet.true_path)
    assert np.std(errors) == pytest.approx(np.mean(sigmas), rel=0.15)
    assert np.mean(sigmas) < math.radians(0.02)  # far below the filter's assumed 0.3° a movement


def test_sim_imu_reply_carries_the_measured_turn_and_older_replies_have_none():
    from isas_crawler.readings import ImuReading

    c = sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=2)
    assert c.imu().turn == 0.0  # no MOVE yet
    c.turn_right()
    reading = c.imu()
    assert reading.raw["yaw_cdeg"] == round(math.degrees(c.measured_turn) * 100)
    assert reading.turn == pytest.approx(c.measured_turn, abs=math.radians(0.005))
    old = {k: 0 for k in ("ax_mg", "ay_mg", "az_mg", "gx_cdps", "gy_cdps", "gz_cdps", "temp_cC")}
    assert ImuReading.from_reply(old).turn is None  # a firmware before the yaw sum


def test_the_sdk_follows_a_drifting_gyro_offset_with_the_rests_either_side_of_each_movement():
    """A board warming at a steady pace (physics.GyroErrors.offset_drift, 0.01 °/s a second: 0.6 °/s a minute)
    moves the zero rate by 0.05 °/s over each gait: GyroZero's mean of the rests before and after a movement is
    its offset over the movement, so every corrected turn is the scaled true turn within the reads' noise;
    a mean over many rests (the estimate through session 7) lags the drift by a growing share."""
    from isas_crawler.motion_model import GYRO_REST_READS, GyroZero
    from isas_crawler.physics import GyroErrors, Physics
    drifting = Physics(gyro=GyroErrors(offset_walk=0.0, offset_drift=math.radians(0.01)))
    c = sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=3, physics=drifting)
    zero, slow = GyroZero(), GyroZero(window=20 * GYRO_REST_READS)
    sigma = drifting.gyro.sample_sigma
    lag = []
    for name in ["forward"] * 8 + ["turn_left"] * 2:
        before = c.true_pose[2]
        moved = c.walk(name)
        true_turn = (c.true_pose[2] - before + math.pi) % (2 * math.pi) - math.pi
        for _ in range(GYRO_REST_READS):
            reading = c.imu()
            zero.rest(reading)
            slow.rest(reading)
        summed, span = c.imu().turn, moved.duration + 0.3
        left = 4 * sigma / math.sqrt(zero.n) * span + 4 * sigma * math.sqrt(0.01 * span)  # reads, sum's samples
        assert abs(zero.correct(summed, moved.duration) - true_turn * (1 + c.gyro.scale)) < left + math.radians(0.01)
        lag.append(slow.correct(summed, moved.duration) - true_turn * (1 + c.gyro.scale))
    assert min(abs(v) for v in lag[-3:]) > math.radians(0.5)  # the long mean: 0.5° a gait and more behind


def test_the_sdk_reads_the_gyro_offset_at_rest_and_takes_it_off_each_turn():
    from isas_crawler.motion_model import GYRO_REST_READS, GYRO_ZERO_WINDOW, GyroZero
    s = sim.load_scene(sim.default_scene_path())
    c = sim.SimCrawler(s, seed=10, gyro_sigma=0.0)
    assert abs(c.gyro.offset) > math.radians(0.3)  # this run's part is well off zero
    zero = GyroZero()
    for _ in range(4 * GYRO_REST_READS):
        zero.rest(c.imu())  # at rest: the IMU's z rate is the offset and its noise (0.2 °/s a read)
    assert zero.rate == pytest.approx(c.gyro.offset, abs=4 * math.radians(0.2) / math.sqrt(zero.n))
    before = c.true_pose[2]
    result = c.walk("turn_left")
    true_turn = (c.true_pose[2] - before + math.pi) % (2 * math.pi) - math.pi
    raw = c.imu().turn
    assert abs(raw - true_turn) > math.radians(1.0)  # the firmware's sum holds the offset over gait and settling
    corrected = zero.correct(raw, result.duration)
    assert corrected == pytest.approx(true_turn * (1 + c.gyro.scale), abs=math.radians(0.4))
    # the estimate follows a wander: the mean of the last window of reads, by default the rests either side of
    # a movement (GYRO_ZERO_WINDOW rests of GYRO_REST_READS reads), nothing older
    z = GyroZero()
    assert z.window == GYRO_ZERO_WINDOW * GYRO_REST_READS == 10
    for v in [0.0] * 200 + [0.01] * GYRO_REST_READS:
        z.rest(v)
    assert z.n == 10 and z.rate == pytest.approx(0.005)  # the rest before a movement and the one after it
    for v in [0.01] * GYRO_REST_READS:
        z.rest(v)
    assert z.rate == pytest.approx(0.01)
    with pytest.raises(ValueError, match="window"):
        GyroZero(window=0)
    with pytest.raises(ValueError, match="finite"):
        z.rest(math.nan)
