"""IMU through the chain: raw MPU-6050 registers in the rig → the firmware's burst read → JSON in mg, 0.01 °/s, 0.01 °C."""

import math
import time

import pytest
import requests

from hil_helpers import get, settled, status
from isas_crawler import Crawler, kinematics, limits


def div_round(num, den):
    """Integer division rounding half away from zero (how the firmware scales the raw values)."""
    q, r = divmod(abs(num), den)
    q += 2 * r >= den
    return q if num >= 0 else -q


def test_imu_values_round_trip(clean):
    twin = clean
    raw = dict(ax=1638, ay=-819, az=16384, gx=131, gy=-262, gz=13, temp=-1700)
    twin.world.hold_imu(raw["ax"], raw["ay"], raw["az"], raw["gx"], raw["gy"], raw["gz"], raw["temp"])
    code, body, _ = get(twin, "imu")
    assert code == 200, body
    expected = {"ax_mg": div_round(raw["ax"] * 1000, 16384), "ay_mg": div_round(raw["ay"] * 1000, 16384),
                "az_mg": div_round(raw["az"] * 1000, 16384), "gx_cdps": div_round(raw["gx"] * 100, 131),
                "gy_cdps": div_round(raw["gy"] * 100, 131), "gz_cdps": div_round(raw["gz"] * 100, 131),
                "temp_cC": div_round(raw["temp"] * 10, 34) + 3653}
    assert {k: body[k] for k in expected} == expected and set(body) == set(expected) | {"yaw_cdeg"}
    assert twin.rig.imu_state()["asleep"] == "0"          # the firmware woke the part up
    twin.world.hold_imu(-16384, 0, 0, 0, 0, -13100, 3400)
    code, body, _ = get(twin, "imu")
    assert (body["ax_mg"], body["gz_cdps"], body["temp_cC"]) == (-1000, -10000, 4653)


def test_imu_absent_or_stuck_is_a_clear_error_in_bounded_time(clean):
    twin = clean
    before = status(twin)["up_ms"]
    for fault, err, name in (("imu_absent", 10, "imu_absent"), ("imu_stuck", 11, "imu_stuck")):
        twin.rig.fault(fault, True)
        try:
            r = requests.get(f"{twin.url}/arduino/imu", auth=("root", "arduino"), timeout=5)
        finally:
            twin.rig.fault(fault, False)
        assert r.status_code == 424 and r.json() == {"err": err, "name": name}
        assert status(twin)["up_ms"] > before                  # still answering, no reset in between
    code, body, _ = get(twin, "imu")
    assert code == 200 and set(body) >= {"ax_mg", "temp_cC"}
    assert twin.rig.resets() == [] and twin.rig.crashes() == []


def test_a_resting_twin_feels_gravity(twin):
    # The world gives the IMU a level body at rest: 1 g on z, no rotation but the z gyro's offset (the part's
    # zero-rate output, physics.Gyro) and noise, 25 °C.
    from isas_crawler.twin.world import GYRO_NOISE, POLL_SIM_S
    twin.world.release_imu()                 # an earlier test may have held values set by hand
    code, body, _ = get(twin, "imu")
    assert code == 200, body
    assert (body["ax_mg"], body["ay_mg"], body["az_mg"]) == (0, 0, 1000)
    assert (body["gx_cdps"], body["gy_cdps"]) == (0, 0)
    # a poll's noise, N(0, GYRO_NOISE² · span), spread over its span of about POLL_SIM_S; two may overlap
    sigma_cdps = 100 * math.degrees(GYRO_NOISE) / math.sqrt(POLL_SIM_S / 2)
    assert abs(body["gz_cdps"] - 100 * math.degrees(twin.world.gyro.offset)) < 5 * sigma_cdps + 1, body
    assert abs(body["temp_cC"] - 2500) <= 1


SETTLE_S = limits.IMU_YAW_SETTLE_MS / 1000  # the sum runs on this long after the gait


def test_imu_yaw_sums_the_z_rate_while_the_gait_runs(clean):
    """The real ELF reads the z rate over I2C while a gait runs and settles, and sums it: with the rate held at
    10 deg/s, IMU's yaw after a MOVE is 10 deg/s times the gait's duration plus the settling, held until the
    next MOVE."""
    twin = clean
    crawler = Crawler.connect(twin.url, password=twin.password, timeout=10)
    try:
        for gz, name in ((1310, "forward"), (-2620, "turn_left")):
            twin.world.hold_imu(0, 0, 16384, 0, 0, gz, 0)
            result = crawler.walk(name)
            settled(twin)
            expected = div_round(gz * 100, 131) * (result.duration + SETTLE_S)  # 0.01 deg
            reading = crawler.imu()
            assert abs(reading.raw["yaw_cdeg"] - expected) <= 0.01 * abs(expected) + 2, (reading.raw, expected)
            assert reading.turn == pytest.approx(math.radians(reading.raw["yaw_cdeg"] / 100), rel=1e-12)
            twin.world.hold_imu(0, 0, 16384, 0, 0, 13100, 0)  # idle: a rate now adds nothing
            assert crawler.imu().raw["yaw_cdeg"] == reading.raw["yaw_cdeg"]
    finally:
        crawler.close()


def test_a_scan_in_the_yaw_sums_settling_does_not_freeze_it(clean):
    """The SDK scans as soon as a MOVE replies, inside the yaw sum's IMU_YAW_SETTLE_MS of settling; the firmware
    samples the z rate through the scan's ping gaps, so the sum sees the body stop. With the z rate held at 10 °/s
    through the gait and set to 0 the moment the MOVE returns, the sum is the gait's 10 °/s and at most part of the
    settling's (the reply's way to the host). Before the fix the ping loop did not sample, and the sum held the
    gait's last rate over the whole settling."""
    twin = clean
    crawler = Crawler.connect(twin.url, password=twin.password, timeout=10, settle_yaw=False)  # the firmware alone
    try:
        twin.world.hold_imu(0, 0, 16384, 0, 0, 1310, 0)
        start_s = twin.rig.time_us() * 1e-6
        result = crawler.walk("forward")
        twin.world.hold_imu(0, 0, 16384, 0, 0, 0, 0)  # the body at rest at once
        turning_s = twin.rig.time_us() * 1e-6 - start_s  # the 10 °/s lasted at most this long (simulated time)
        crawler.scan(readings=2)
        settled(twin)
        rate = div_round(1310 * 100, 131)  # 0.01 deg/s
        got = crawler.imu().raw["yaw_cdeg"]
        frozen = rate * (result.duration + SETTLE_S)  # the sum that held the gait's rate to the settling's end
        # (the bound tells the two apart when the host set the rate within the settling, as it does but on a
        # host too slow to answer a reply in 300 ms of simulated time)
        assert rate * result.duration - 2 <= got <= rate * (turning_s + 0.02), (got, frozen, turning_s, result)
    finally:
        crawler.close()


def test_a_move_returns_once_the_yaw_sum_has_ended_so_imu_at_once_reads_it_whole(clean):
    """Crawler.settle_yaw (default on): move() returns once the robot's clock is IMU_YAW_SETTLE_MS past the MOVE's
    reply, so an imu() at once reads the finished sum, the span GyroZero.correct assumes. With the z rate held at
    10 °/s through the gait and its settling, the imu() read the moment the MOVE returns is the 10 °/s over both."""
    twin = clean
    crawler = Crawler.connect(twin.url, password=twin.password, timeout=10)
    try:
        assert crawler.settle_yaw
        twin.world.hold_imu(0, 0, 16384, 0, 0, 1310, 0)
        result = crawler.walk("forward")
        got = crawler.imu().raw["yaw_cdeg"]
        expected = div_round(1310 * 100, 131) * (result.duration + SETTLE_S)  # 0.01 deg
        assert abs(got - expected) <= 0.01 * abs(expected) + 2, (got, expected)
    finally:
        crawler.close()


def test_imu_yaw_after_a_turn_in_the_twin_is_the_turn(clean):
    """With the world's own gyro (each poll's rotation handed to the rig as a z-rate segment, played a poll late
    in simulated time), the firmware's sum over the gait and its settling is the MOVE's true turn: to the 10 ms
    sampling of the segments' edges without the gyro's noise, and within that noise with it, once the SDK has
    taken off the zero-rate offset it read at rest (motion_model.GyroZero; the part's offset, physics.Gyro)."""
    from isas_crawler.motion_model import GyroZero
    twin = clean
    twin.world.release_imu()
    crawler = Crawler.connect(twin.url, password=twin.password, timeout=10)
    noise = twin.world.gyro_noise
    errors = []
    try:
        for gyro_noise in (0.0, noise):
            twin.world.gyro_noise = gyro_noise
            for name in ("turn_left", "turn_right", "forward", "step_right"):
                twin.world.gyro_noise = 0.0  # the offset alone, read at rest (the noise of a read: not this test's)
                settled(twin)
                zero = GyroZero()
                zero.rest(crawler.imu())
                twin.world.gyro_noise = gyro_noise
                before = twin.world.true_pose[2]
                result = crawler.walk(name)
                true_turn = float(kinematics.wrap(twin.world.wait_rest()[2] - before))
                settled(twin)
                turn = zero.correct(crawler.imu().turn, result.duration)
                errors.append((name, gyro_noise, math.degrees(turn - true_turn)))
                allowed = math.radians(0.1) + 0.02 * abs(true_turn) + 4 * gyro_noise * math.sqrt(result.duration)
                assert abs(turn - true_turn) < allowed, errors
    finally:
        twin.world.gyro_noise = noise
        crawler.close()
