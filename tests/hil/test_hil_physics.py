"""The twin's physical world (issue 13): each ping's echo comes from the same HC-SR04 acoustics as SimCrawler's,
through the rig's per-ping echo queue and the real firmware; its walk has the walking errors."""

import time

import numpy as np
import pytest

from hil_helpers import SPEED, settled
from isas_crawler import sim
from isas_crawler.physics import Physics
from isas_crawler.robot import Crawler


def test_twin_sonar_replies_come_from_the_same_world_as_simcrawlers(fresh_twin):
    scene = sim.load_scene(sim.default_scene_path())
    twin = fresh_twin(seed=7, physics=Physics())
    assert twin.world.sonar is not None and twin.world.physics.describe() == "physical"
    # and a second pose, facing the bottom-left corner (a retro-reflector) with the slanted wall on one side
    corner = (0.3, 0.3, 3.93)
    crawler = Crawler.connect(twin.url, password="arduino", timeout=20)
    try:
        scans = [crawler.scan(readings=10)]
        assert twin.rig.echo_queue()["used"] == [10, 10, 10, 10]
        twin.world.set_pose(corner)
        scans.append(crawler.scan(readings=10))
    finally:
        crawler.close()
    # SimCrawler at the same poses with the same seed draws the same pings (sensors in turn, pose by pose)
    simulated = sim.SimCrawler(scene, seed=7)
    wanted = [simulated.scan(readings=10)]
    simulated.true_pose = corner
    wanted.append(simulated.scan(readings=10))
    heard = 0
    for scan, want_scan in zip(scans, wanted):
        for got, want in zip(scan, want_scan):
            assert len(got.raw) == len(want.raw) == 10
            for g, w in zip(got.raw, want.raw):
                assert (g is None) == (w is None), (got.raw, want.raw)
                if g is not None:
                    heard += 1
                    assert abs(g - w) <= 0.0011, (got.raw, want.raw)  # the firmware's µs timer and whole mm
    assert heard > 40


def test_the_physical_twin_walks_with_the_surfaces_bias(fresh_twin):
    twin = fresh_twin(seed=3, physics=Physics().without("tails", "slips"), motion_noise=(0.0, 0.0))
    bias = twin.world.walker.bias
    assert bias == sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=3).gait_bias
    crawler = Crawler.connect(twin.url, password="arduino", timeout=30)
    try:
        before = np.array(twin.world.true_pose)
        crawler.forward()
        after = np.array(twin.world.wait_rest())
    finally:
        crawler.close()
    step = after - before
    # the nominal forward step is straight ahead; the bias turns it and scales it, as walking.GaitBias says
    dist = float(np.hypot(step[0], step[1]))
    assert abs(dist / 0.03 - bias.scale) < 0.2
    assert step[2] * bias.yaw_per_m > 0  # it drifts the way the surface's bias says


def test_the_physical_twins_gyro_at_rest_is_the_parts_offset_and_white_noise(fresh_twin):
    """The rig's MPU-6050 adds the run's zero-rate offset and white noise per sample (physics.Gyro, the same draws
    of offset and scale as SimCrawler's for the seed): reads at rest through the firmware scatter by the part's
    0.08 °/s around the offset, not by the ideal world's random walk (≈ 1 °/s a read)."""
    from isas_crawler.physics import GyroErrors
    twin = fresh_twin(seed=5, physics=Physics())
    simulated = sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=5)
    assert twin.world.gyro.scale == simulated.gyro.scale
    walked = 4 * GyroErrors().offset_walk * np.sqrt(twin.rig.time_us() * 1e-6)  # the twin's offset wanders on
    assert abs(twin.world.gyro.offset - simulated.gyro.offset) < walked
    assert twin.world.gyro_noise == 0.0  # no random walk: the part's own noise only
    crawler = Crawler.connect(twin.url, password="arduino", timeout=20)
    try:
        reads = np.array([crawler.imu().gyro[2] for _ in range(60)])
    finally:
        crawler.close()
    errors = twin.rig.gyro_errors()
    # the noise figure is the part's at the DLPF setting the firmware leaves (it writes no CONFIG, SMPLRT_DIV)
    assert (errors["dlpf_cfg"], errors["smplrt_div"], errors["sample_us"]) == ("0", "0", "125")
    sigma = GyroErrors().sample_sigma
    assert abs(reads.mean() - simulated.gyro.offset) < 4 * sigma / np.sqrt(len(reads)) + walked + np.radians(0.01)
    assert 0.6 * sigma < reads.std() < 1.5 * sigma, np.degrees(reads.std())


@pytest.mark.parametrize("then", ["settle", "scan"])
def test_the_firmwares_yaw_sum_in_the_twin_is_simcrawlers_measured_turn(fresh_twin, then):
    """Same seed, same gyro: the firmware's sum of the rig's z rate over a MOVE and its settling (the twin) is
    what SimCrawler's gyro (physics.Gyro.measure) makes of the same true turn and duration: the turn through the
    scale error plus the offset over the gait, within the 10 ms sampling of the segments, the offset's wander
    and the part's noise; and GyroZero's rest reads take the offset off to the scaled true turn. then="scan":
    the SDK does not wait for the sum's settling (settle_yaw=False) and scans at once after the MOVE's reply, so the
    scan's pings fall in the settling (the firmware keeps sampling through the ping gaps; it once held the gait's
    last rate there)."""
    from isas_crawler import kinematics, limits
    from isas_crawler.motion_model import GYRO_REST_READS, GyroZero
    from isas_crawler.physics import GyroErrors
    twin = fresh_twin(seed=8, physics=Physics(), motion_noise=None)  # a motion's heading error too
    simulated = sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=8)
    gyro = simulated.gyro
    assert abs(gyro.offset) > np.radians(0.3)  # this seed's part is well off zero: the sum must show it
    crawler = Crawler.connect(twin.url, password="arduino", timeout=30, settle_yaw=then == "settle")
    rows = []
    try:
        settled(twin)  # the start-up's servo moves (to their centres) are over before the first rest reads
        twin.world.wait_rest()
        zero = GyroZero()
        for name in ("turn_left", "forward", "turn_right"):
            for _ in range(GYRO_REST_READS):
                zero.rest(crawler.imu())
            before = twin.world.true_pose[2]
            result = crawler.walk(name)
            if then == "scan":
                crawler.scan(readings=10)
            true_turn = float(kinematics.wrap(twin.world.wait_rest()[2] - before))
            settled(twin)
            summed = crawler.imu().turn
            span = result.duration + limits.IMU_YAW_SETTLE_MS / 1000
            expected = true_turn * (1 + gyro.scale) + gyro.offset * span  # SimCrawler's sum, without the wander
            corrected = zero.correct(summed, result.duration)
            rows.append((name, np.degrees([true_turn, summed, expected, corrected])))
            # the firmware holds each 10 ms sample of the rate (IMU_YAW_PERIOD_MS) to the next: against the twin's
            # z rate, one constant segment a world poll (the gait turns at up to ~60 °/s), a sample a few ms late
            # (the firmware busy answering a command: 13-14 ms apart) at a segment's edge is off by that rate times
            # the delay, ≤ 0.25°; 0.15° + 2 % of the turn holds it for a turn (0.43° at 14°), and a forward step's
            # rates are small. (Session 8's 0.2-0.8° misses were the sampler's 20-24 ms stalls while the firmware
            # sent a command's reply, against segments that overlapped and a heading error played as a burst
            # after the servos rested: docs/twin.md.)
            assert abs(summed - expected) < np.radians(0.15) + 0.02 * abs(true_turn), rows
            # what GyroZero's mean of zero.n reads leaves of the offset, at 4 sigma, over the summed span
            left = 4 * GyroErrors().sample_sigma / np.sqrt(zero.n) * span
            assert abs(corrected - true_turn * (1 + gyro.scale)) < np.radians(0.15) + 0.02 * abs(true_turn) + left, rows
    finally:
        crawler.close()


def test_the_physical_twin_walks_as_simcrawler_for_the_same_seed(fresh_twin):
    """Through the firmware: each MOVE's pulses walk the twin's body with the surface's bias, and once the servos
    rest its random errors (walking.Walker.movement, heavy tails and slips) from the seed's stream, as SimCrawler
    draws them: the same motions from the same seed end at the same true pose."""
    twin = fresh_twin(seed=6, physics=Physics(), motion_noise=None)  # the walk's random errors on
    simulated = sim.SimCrawler(sim.load_scene(sim.default_scene_path()), seed=6)
    crawler = Crawler.connect(twin.url, password="arduino", timeout=30)
    try:
        for name in ("forward", "turn_left", "step_right"):
            crawler.walk(name)
            crawler.status()  # a command: the world has seen the servos rest
            simulated.walk(name)
            got, want = np.array(twin.world.wait_rest()), simulated.true_pose
            assert np.hypot(*(got - want)[:2]) < 1e-3 and abs(got[2] - want[2]) < np.radians(0.05), (name, got, want)
        assert twin.world.motions == 3  # one motion a MOVE: a gait never rests the servos halfway
    finally:
        crawler.close()


def test_the_sdk_follows_a_drifting_gyro_offset_through_the_firmware(fresh_twin):
    """A board warming at a steady pace (physics.GyroErrors.offset_drift: 0.01 °/s more every second of simulated
    time, scans and waits included) in the rig's MPU-6050: in the Controller's order (MOVE, scan, the rest's IMU
    reads, then the firmware's yaw sum), GyroZero's mean of the rests either side of each MOVE takes off the offset
    the sum held, to the scaled true turn; the mean of many rests (the SDK's estimate through session 7) lags the
    drift by more than half a degree a gait."""
    from isas_crawler import kinematics, limits
    from isas_crawler.motion_model import GYRO_REST_READS, GyroZero
    from isas_crawler.physics import GyroErrors
    drift = np.radians(0.01)
    twin = fresh_twin(seed=8, physics=Physics(gyro=GyroErrors(offset_walk=0.0, offset_drift=drift)))
    gyro = twin.world.gyro
    crawler = Crawler.connect(twin.url, password="arduino", timeout=30)
    rows = []
    try:
        zero, slow = GyroZero(), GyroZero(window=20 * GYRO_REST_READS)

        def rest():
            t = twin.rig.time_us()
            for _ in range(GYRO_REST_READS):
                reading = crawler.imu()
                zero.rest(reading)
                slow.rest(reading)
            return 0.5 * (t + twin.rig.time_us()) * 1e-6

        rested = rest()
        for name in ("forward", "turn_left", "forward", "forward", "turn_right", "forward"):
            before = twin.world.true_pose[2]
            started = twin.rig.time_us() * 1e-6
            result = crawler.walk(name)
            true_turn = float(kinematics.wrap(twin.world.wait_rest()[2] - before))
            crawler.scan(readings=10)
            settled(twin)
            rested_before, rested = rested, rest()
            summed = crawler.imu().turn
            span = result.duration + limits.IMU_YAW_SETTLE_MS / 1000
            scaled = true_turn * (1 + gyro.scale)
            corrected, lagging = zero.correct(summed, result.duration), slow.correct(summed, result.duration)
            rows.append((name, np.degrees([true_turn, summed, corrected, lagging])))
            # left: the reads' noise (4 sigma of the mean), the sum's samples, and the drift between the middle of
            # the two rests and the middle of the MOVE's sum (the scan comes between the MOVE and the second rest)
            off_centre = abs(0.5 * (rested_before + rested) - (started + 0.5 * span))
            left = (4 * GyroErrors().sample_sigma * (span / np.sqrt(zero.n) + np.sqrt(0.01 * span))
                    + drift * off_centre * span)
            assert abs(corrected - scaled) < np.radians(0.15) + 0.02 * abs(true_turn) + left, rows
        assert abs(lagging - scaled) > np.radians(0.5), rows
    finally:
        crawler.close()


def test_a_busy_world_holds_the_twins_time_and_a_turn_still_reaches_the_yaw_sum(fresh_twin):
    """The world takes a lease on the rig's time (world.LEASE_S, rig `lease`): while its poll cannot run (here: a
    host so busy that the world's step is blocked for 0.6 s of wall time in the middle of a turn), simulated time
    stops at most LEASE_S after the last poll instead of running on without the world; so the turn, its
    end-of-motion slip included, is still in the firmware's sum of the z rate: the SDK's corrected turn is the
    scaled true turn. Once the world is stopped, the rig runs free of the lease again."""
    import threading
    from isas_crawler import kinematics
    from isas_crawler.motion_model import GYRO_REST_READS, GyroZero
    from isas_crawler.physics import GyroErrors
    from isas_crawler.twin import world as worldmod
    twin = fresh_twin(seed=5, physics=Physics(), motion_noise=None)
    world = twin.world
    assert twin.rig.lease()["lease_us"] == int(worldmod.LEASE_S * 1e6)
    crawler = Crawler.connect(twin.url, password="arduino", timeout=30)
    try:
        zero = GyroZero()
        for _ in range(GYRO_REST_READS):
            zero.rest(crawler.imu())
        before = world.true_pose[2]
        stalls = twin.rig.lease()["stalls"]
        blocked = {}

        def busy_host():
            time.sleep(1.0)                            # mid-gait (a turn takes 3.8 s of simulated time)
            with world._step_lock:                     # the world's poll (and the REST front's) cannot run
                t0 = twin.rig.time_us()
                time.sleep(0.6)
                blocked["sim_us"] = twin.rig.time_us() - t0
        t = threading.Thread(target=busy_host)
        t.start()
        result = crawler.walk("turn_left")
        t.join()
        true_turn = float(kinematics.wrap(world.wait_rest()[2] - before))
        settled(twin)
        for _ in range(GYRO_REST_READS):
            zero.rest(crawler.imu())
        corrected = zero.correct(crawler.imu().turn, result.duration)
        # simulated time stood still within the lease (plus a slice, 1 ms), though the wall clock went on 0.6 s
        assert blocked["sim_us"] <= worldmod.LEASE_S * 1e6 + 2000, blocked
        assert twin.rig.lease()["stalls"] > stalls
        span = result.duration + 0.3
        left = 4 * GyroErrors().sample_sigma * (span / np.sqrt(zero.n) + np.sqrt(0.01 * span))
        assert abs(corrected - true_turn * (1 + world.gyro.scale)) < np.radians(0.15) + 0.02 * abs(true_turn) + left
    finally:
        crawler.close()
    world.stop()
    assert twin.rig.lease()["lease_us"] == 0


def test_calibrate_gyro_through_the_firmware_in_the_physical_twin(fresh_twin):
    """`crawler calibrate gyro` in the twin (runs.demo.calibrate_gyro_in_twin, what `crawler demo --calibrate-gyro`
    runs first): the crawler turns in place through the firmware, each MOVE's yaw sum less the zero rate read at
    rest, a simulated operator reads the twin's world; the fit finds the part's scale (the world's gyro) within
    its standard error, and the crawler stands at the start again."""
    from types import SimpleNamespace
    from isas_crawler.runs.demo import calibrate_gyro_in_twin
    scene = sim.load_scene(sim.default_scene_path())
    # twice the suite's twin speed: 44 MOVEs (the test's time; the twin's lease keeps the world in step)
    twin = fresh_twin(seed=13, physics=Physics(), motion_noise=None, speed=2 * SPEED)
    assert abs(twin.world.gyro.scale) > 0.02  # seed 13's part reads turns 2.6 % short
    crawler = Crawler.connect(twin.url, password="arduino", timeout=30)
    try:
        target = SimpleNamespace(crawler=crawler, twin=twin, truth=lambda: twin.world.wait_rest(timeout=30))
        cal, fit = calibrate_gyro_in_twin(target, scene, seed=13, turns=1, series=2)
    finally:
        crawler.close()
    assert fit.series == 2 and fit.scale_sigma < 0.002
    assert abs(fit.scale - twin.world.gyro.scale) < 4 * fit.scale_sigma + 0.001, (fit, twin.world.gyro.scale)
    assert cal.gyro.scale == fit.scale and cal.gyro.calibrated
    assert np.allclose(twin.world.true_pose, scene.start)
