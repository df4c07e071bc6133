"""World coupling without the rig: decoded pulses → frames → the SDK's gait kinematics → the true pose."""

import math

import numpy as np
import pytest

from isas_crawler import calibration, gait, kinematics, sim
from isas_crawler.twin.rig import Pulse, Reply, Trace
from isas_crawler.physics import Physics
from isas_crawler.twin.world import World

IDEAL = Physics.ideal()  # these tests compute the ideal world's walk; the physical one is tested at the end


def pulses_of(frames, powered=True):
    """The pulses a rig would decode for commanded frames: servo i rises i·2.5 ms into each 20 ms frame.

    The servos keep being refreshed after the last frame; one more refresh closes it.
    """
    out = []
    for t_s, widths in [*frames, (frames[-1][0] + 0.02, frames[-1][1])]:
        for servo, width in enumerate(widths):
            out.append(Pulse(servo, int(round(t_s * 1e6)) + 2500 * servo, width, 20000, powered, ""))
    return out


@pytest.fixture
def scene():
    return sim.load_scene(sim.default_scene_path())


@pytest.mark.parametrize("move", [(-60, 0, 0, 0, 100, 1), (0, 60, -60, 0, 100, 2), (0, 60, 60, 0, 100, 1)])
def test_measured_pulses_move_the_pose_as_the_gait_model_says(scene, move):
    world = World(scene, rig=None, physics=IDEAL, motion_noise=(0.0, 0.0))
    frames = gait.commanded_trace(move)
    expected = kinematics.compose(np.array(scene.start, dtype=float), kinematics.gait_displacement(frames))
    half = len(frames) // 2
    world.consume(pulses_of(frames[:half]))           # two polls: the seam between them must not lose motion
    world.consume(pulses_of(frames[half:]))
    assert np.allclose(world.true_pose, expected, atol=1e-9)
    assert world.true_pose != tuple(scene.start)


def test_unpowered_servos_move_nothing(scene):
    world = World(scene, rig=None, physics=IDEAL, motion_noise=(0.0, 0.0))
    world.consume(pulses_of(gait.commanded_trace((0, 0, 0, 0, 100, 1))[:1]))
    world.consume(pulses_of(gait.commanded_trace((-60, 0, 0, 0, 100, 1), t0=1.0), powered=False))
    assert world.true_pose == tuple(float(v) for v in scene.start)


def test_motion_noise_is_seeded_and_scales_with_the_step(scene):
    frames = gait.commanded_trace((-60, 0, 0, 0, 100, 3))
    poses = []
    for seed in (7, 7, 8):
        world = World(scene, rig=None, physics=IDEAL, seed=seed)
        world.consume(pulses_of(frames))
        poses.append(world.true_pose)
    assert poses[0] == poses[1] != poses[2]
    clean = World(scene, rig=None, physics=IDEAL, motion_noise=(0.0, 0.0))
    clean.consume(pulses_of(frames))
    assert math.dist(poses[0][:2], clean.true_pose[:2]) < 0.02


def test_ranges_come_from_the_sdk_cone_casting(scene):
    world = World(scene, rig=None, physics=IDEAL)
    cal = calibration.default_calibration()
    assert world.ranges() == [sim.cast_cone(scene, scene.start, b) for b in cal.beams]


def test_rig_reply_parsing():
    reply = Reply.parse("ok trace n=2 now=1040512 next=1020340 lost=0 2,1000331,1500,20000,p 3,1020340,2610,20000,pH")
    assert reply.int("now") == 1040512 and reply.values["lost"] == "0"
    pulses = [Pulse.parse(t) for t in reply.tokens if t.count(",") == 4]
    assert pulses == [Pulse(2, 1000331, 1500, 20000, True, ""), Pulse(3, 1020340, 2610, 20000, True, "H")]
    assert Pulse.parse("0,5,900,20000,uL") == Pulse(0, 5, 900, 20000, False, "L")
    assert Trace((), 1, 0, False).lost is False


def test_edge_jitter_inside_the_dead_band_moves_nothing(scene):
    world = World(scene, rig=None, physics=IDEAL, motion_noise=(0.0, 0.0))
    standing = gait.commanded_trace((0, 0, 0, 0, 100, 1))[-1][1]     # on the front and back feet
    jitter = [(0.02 * i, [w + (i % 3) - 1 for w in standing]) for i in range(200)]
    world.consume(pulses_of(jitter))
    assert world.true_pose == tuple(float(v) for v in scene.start)


def test_imu_registers_of_a_level_body():
    from isas_crawler.twin.world import imu_raw
    ax, ay, az, gx, gy, gz, temp = imu_raw()
    assert (ax, ay, az, gx, gy, gz) == (0, 0, 16384, 0, 0, 0)        # 1 g on +z at ±2 g full scale
    assert abs(temp / 340 + 36.53 - 25.0) < 0.01                     # the datasheet's temperature formula
    assert imu_raw(math.radians(10))[5] == 1310                        # 131 LSB per °/s
    assert imu_raw(-100.0)[5] == -32768                                # saturates like the part


def test_turning_shows_on_the_gyro(scene):
    """consume() keeps the body's true rotation and the frames' span: what the gyro segment is made of."""
    world = World(scene, rig=None, physics=IDEAL, motion_noise=(0.0, 0.0))
    frames = gait.commanded_trace((0, 60, -60, 0, 100, 1))
    world.consume(pulses_of(frames))
    span = frames[-1][0] - frames[0][0]
    assert world.turned / world.turn_span_s == pytest.approx(kinematics.gait_displacement(frames)[2] / span, rel=0.05)
    assert world.turned == pytest.approx(world.true_pose[2] - scene.start[2], abs=1e-12) != 0.0
    noisy = World(scene, rig=None, physics=IDEAL, seed=3)
    noisy.consume(pulses_of(frames))
    assert noisy.turned == pytest.approx(noisy.true_pose[2] - scene.start[2], abs=1e-12)  # the true, noisy turn
    assert noisy.turned != world.turned


def test_a_late_gyro_segment_plays_faster_to_end_within_the_lag():
    """Frames that ended long ago play shorter (the rotation's sum is the same, its rate higher), so a busy host's
    late poll does not push the turn past the firmware's settling; never under two 10 ms samples."""
    from isas_crawler.twin.world import GYRO_LAG_S, GYRO_SEGMENT_MIN_S, gyro_duration

    assert gyro_duration(0.05, 0.0) == 0.05  # in time: as long as the frames lasted
    assert gyro_duration(0.05, GYRO_LAG_S - 0.03) == pytest.approx(0.03)  # late: ends GYRO_LAG_S after the frames
    assert gyro_duration(0.05, 1.0) == GYRO_SEGMENT_MIN_S  # very late: as short as the firmware can still see
    assert gyro_duration(5.0, 0.0) == GYRO_LAG_S  # frames across a gap in the pulses do not play for seconds


def test_gyro_segments_sum_to_the_turns_however_they_round_and_saturate():
    """Each segment's raw rate is whole LSB; the rounding carries over, so the segments' sum is the turns' sum to
    half an LSB of the last segment. A rate beyond the part's range saturates and the excess is lost, as on the
    part: it does not leak into a later segment (a jump of the legs must not show up in the next turn)."""
    from isas_crawler.twin.world import IMU_LSB_PER_DPS, gyro_segment

    rng = np.random.default_rng(5)
    turns, spans = rng.normal(0, 0.05, 200), rng.uniform(0.02, 0.3, 200)
    residual, total = 0.0, 0.0
    for turn, span in zip(turns, spans):
        gz, us, residual = gyro_segment(turn, span, residual)
        assert isinstance(gz, int) and -32768 <= gz <= 32767 and us == round(span * 1e6)
        total += gz * us * 1e-6 / IMU_LSB_PER_DPS  # degrees the firmware would sum
    assert abs(total - math.degrees(turns.sum())) <= 0.5 * us * 1e-6 / IMU_LSB_PER_DPS + 1e-9
    gz, us, residual = gyro_segment(math.radians(90), 0.1)  # 900 °/s: beyond ±250 °/s
    assert gz == 32767 and abs(residual) <= 0.5 * 0.1
    assert gyro_segment(math.radians(-90), 0.1)[0] == -32768
    assert gyro_segment(0.0, 0.5, residual)[0] == 0  # nothing of the lost excess comes later


def test_a_wall_stops_the_twin_body_as_it_stops_the_simulated_crawler():
    wall = sim.scene_from_dict({"walls": [[[0.2, -1.0], [0.2, 1.0]]], "start": [0.0, 0.0, 0.0]})
    world = World(wall, rig=None, physics=IDEAL, motion_noise=(0.0, 0.0))
    t0 = 0.0
    for _ in range(12):  # about 0.36 m of forward steps towards a wall 0.2 m ahead
        frames = gait.commanded_trace((-60, 0, 0, 0, 100, 1), t0=t0)
        world.consume(pulses_of(frames))
        t0 = frames[-1][0] + 0.1
    x = world.true_pose[0]
    assert world.contacts > 0 and 0.2 - sim.BODY_RADIUS - sim.CONTACT_STEP <= x <= 0.2 - sim.BODY_RADIUS
    assert sim.clearance(wall.segments, np.array(world.route)[:, :2]).min() >= sim.BODY_RADIUS - 1e-9


def test_a_seed_gives_the_same_path_however_the_polls_batch_the_frames(scene):
    walk = gait.commanded_trace((-60, 0, 0, 0, 100, 2))
    frames = walk + gait.commanded_trace((0, 60, -60, 0, 100, 1), t0=walk[-1][0] + 0.5)
    pulses = pulses_of(frames)
    ends = []
    for cuts in ((), (7, 40, 41, 90), tuple(range(5, len(pulses), 13))):  # one poll, a few, many
        world = World(scene, rig=None, physics=IDEAL, seed=11)
        for a, b in zip((0,) + cuts, cuts + (len(pulses),)):
            world.consume(pulses[a:b])
        ends.append(world.true_pose)
    assert ends[0] == ends[1] == ends[2] and ends[0] != tuple(scene.start)


def test_physical_world_walks_with_the_walking_errors_and_queues_each_pings_echo(scene):
    """The default world is the physical one: frames go through the surface's bias (walking.GaitBias), the
    pings of a pose come from the acoustics, drawn as SimCrawler draws them, and go to the rig's echo queue."""
    frames = gait.commanded_trace((-60, 0, 0, 0, 100, 1), gait.rest_us(), calibration.default_calibration())

    class EchoRig:
        def __init__(self):
            self.queued, self.ranges = {}, None

        def set_ranges(self, mm):
            self.ranges = mm

        def clear_echoes(self, sensor="all"):
            self.queued = {}

        def queue_echoes(self, sensor, echoes):
            self.queued[sensor] = list(echoes)
            return len(echoes)

    rig = EchoRig()
    physical = World(scene, rig=rig, seed=4, motion_noise=(0.0, 0.0),
                     physics=Physics().without("tails", "slips"))
    ideal = World(scene, rig=None, seed=4, motion_noise=(0.0, 0.0), physics=IDEAL)
    for w in (physical, ideal):
        w.consume(pulses_of(frames))
    bias = physical.walker.bias
    assert bias == sim.SimCrawler(scene, seed=4).gait_bias
    step_p = np.array(physical.true_pose) - np.array(scene.start)
    step_i = np.array(ideal.true_pose) - np.array(scene.start)
    assert np.hypot(*step_p[:2]) == pytest.approx(np.hypot(*step_i[:2]) * bias.scale, rel=2e-3)
    assert step_p[2] == pytest.approx(bias.yaw_per_m * np.hypot(*step_i[:2]), rel=0.05)
    physical.push_ranges()
    assert sorted(rig.queued) == [0, 1, 2, 3] and all(len(v) == 10 for v in rig.queued.values())
    again = sim.SimCrawler(scene, seed=4)
    again.true_pose = physical.true_pose
    fresh = World(scene, rig=EchoRig(), seed=4, physics=Physics())
    want = fresh.ping_readings(physical.true_pose)
    assert [r.raw for r in again.scan()] == [tuple(None if v is None else int(round(v * 1000)) / 1000.0 for v in rs)
                                            for rs in want]
    queued_before = dict(rig.queued)
    physical.push_ranges()  # the same pose: its pings are queued once
    assert rig.queued == queued_before


@pytest.mark.parametrize("name", ["forward", "turn_left", "step_right"])
def test_the_physical_twin_walks_as_simcrawler_does_for_the_same_seed(scene, name):
    """One walking model: the twin's world applies the surface's bias frame by frame and, once the servos rest,
    the random errors of walking.Walker.movement per movement (heavy tails, slips), from the same random stream
    as SimCrawler's: the same seed and motion end at the same true pose (to the bias's path length, < 0.2 mm)."""
    cal = calibration.default_calibration()
    errors = []
    for seed in range(6):
        simulated = sim.SimCrawler(scene, seed=seed)
        simulated.walk(name)
        simulated.walk(name)
        world = World(scene, rig=None, seed=seed, physics=Physics())
        us = gait.rest_us(cal)
        for k in range(2):  # two motions, each ended by a poll that finds the servos at rest
            frames = gait.commanded_trace(cal.profiles[name].move, us, cal, t0=10.0 * k)
            half = len(frames) // 2
            world.consume(pulses_of(frames[:half])[:-4])
            world.consume([])  # a poll with no new frame (a busy host) mid-gait: not a rest
            assert not world.servos_resting and world.motions == k
            world.consume(pulses_of(frames[half:]))
            rest = [(frames[-1][0] + 0.04 + 0.02 * i, frames[-1][1]) for i in range(2)]
            world.consume(pulses_of(rest))  # three frames unchanged: at rest
            assert not world.servos_moved and world.servos_resting
            errors.append(world.end_motion())
            us = frames[-1][1]
        assert world.motions == 2
        d = np.array(world.true_pose) - simulated.true_pose
        assert np.hypot(*d[:2]) < 2e-4 and abs(d[2]) < 1e-9, (seed, d)
    errors = np.array(errors)
    assert np.all(np.abs(errors).sum(axis=1) > 0)  # every motion had its own error
    quiet = World(scene, rig=None, seed=0, physics=Physics(), motion_noise=(0.0, 0.0))
    quiet.consume(pulses_of(gait.commanded_trace(cal.profiles[name].move, gait.rest_us(cal), cal)))
    assert quiet.end_motion() is None and quiet.motions == 0  # motion_noise (0, 0): the bias alone


def test_a_motion_is_matched_to_its_profile_and_count():
    from isas_crawler.twin.world import nearest_profile
    cal = calibration.default_calibration()
    for name, profile in cal.profiles.items():
        for n in (1, 2, 3):
            got, k = nearest_profile(cal, n * np.asarray(profile.mean) * 1.1)  # a biased step still matches
            assert got is profile and k == n, (name, n)
    assert nearest_profile(cal, (0.004, 0.0, 0.0))[1] == 0  # a start-up nudge is not a movement


@pytest.mark.parametrize("name", ["turn_left", "forward"])
def test_a_moves_heading_error_drawn_at_its_line_plays_on_the_gyro_while_it_walks(scene, name):
    """A MOVE line seen on its way to the sketch (World.plan_move, the REST front's before_command) has its walking
    errors drawn at once, from the same stream as SimCrawler's: the pose takes them at the motion's end (the same
    end pose), while the gyro plays their rotation as the body walks (in proportion to the path), not in one burst
    after the servos rest; what the gyro plays adds up to the body's whole turn."""
    cal = calibration.default_calibration()
    move = cal.profiles[name].move
    for seed in range(4):
        simulated = sim.SimCrawler(scene, seed=seed)
        simulated.walk(name)
        world = World(scene, rig=None, seed=seed, physics=Physics())
        us = gait.rest_us(cal)
        world.consume(pulses_of([(0.02 * i, us) for i in range(4)]))  # at rest: the pulses are known
        assert world.servos_resting
        plan = world.plan_move("MOVE," + ",".join(str(v) for v in move) + "\r\n")
        assert plan is not None and world.plan_move("STATUS\r\n") is None
        frames = gait.commanded_trace(move, us, cal, t0=0.1)
        half = len(frames) // 2
        gyro = body = 0.0
        world.consume(pulses_of(frames[:half])[:-4])
        gyro, body = gyro + world.gyro_turn, body + world.turned
        world.consume(pulses_of(frames[half:]))
        gyro, body = gyro + world.gyro_turn, body + world.turned
        assert gyro - body == pytest.approx(float(plan["error"][2]), abs=1e-9)  # all of it while walking
        world.consume(pulses_of([(frames[-1][0] + 0.04 + 0.02 * i, frames[-1][1]) for i in range(2)]))
        error = world.end_motion()
        assert error is plan["error"] and abs(world.gyro_turn) < 1e-9  # nothing left to play at rest
        d = np.array(world.true_pose) - simulated.true_pose
        assert np.hypot(*d[:2]) < 2e-4 and abs(d[2]) < 1e-9, (seed, d)
        assert gyro == pytest.approx(body + world.turned, abs=1e-9)  # the gyro's rotation is the body's whole turn
    # a line the world did not see: the motion's end draws its errors, and the gyro plays them there
    world = World(scene, rig=None, seed=0, physics=Physics())
    world.consume(pulses_of(gait.commanded_trace(move, gait.rest_us(cal), cal)))
    world.consume(pulses_of([(10.0 + 0.02 * i, frames[-1][1]) for i in range(4)]))
    error = world.end_motion()
    assert error is not None and world.gyro_turn == pytest.approx(world.turned)
