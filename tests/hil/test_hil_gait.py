"""MOVE and STOP as the pins show them: the servo pulses the rig decoded, and the true pose they produce."""

import math
import threading
import time

import numpy as np

from hil_helpers import (FRAME_US, JITTER_US, LIMITS, RAMP_US, current_widths, expected_segments, get,
                         same_segments, segments, sim_wait, trace_since)
from isas_crawler import Crawler, gait, kinematics
from isas_crawler.twin.world import FrameBuilder


def test_move_traces_show_the_gait_within_limits_ramped_at_50hz(clean):
    twin = clean
    move = (-60, 40, -40, 20, 80, 1)
    t0 = twin.rig.time_us()
    start_us = current_widths(twin)
    code, body, _ = get(twin, "move/" + "/".join(map(str, move)))
    assert code == 200 and body["move"] == 1 and body["done"] == 1, body
    time.sleep(0.1)
    pulses = trace_since(twin, t0)
    assert pulses, "no servo pulses during a MOVE"
    for p in pulses:
        lo, hi = LIMITS[p.servo]
        assert lo <= p.width_us <= hi, p          # no command, ramp or edge jitter ever exceeds a limit
        assert p.limit == "", p                  # nor does the rig flag it (it checks config.h's limits)
        assert p.powered
    for servo in range(4):
        mine = [p for p in pulses if p.servo == servo]
        widths = np.array([p.width_us for p in mine])
        assert np.all(np.abs(np.diff(widths)) <= RAMP_US + 2 * JITTER_US), f"servo {servo} jumps"
        periods = np.array([p.period_us for p in mine[1:]])
        assert np.all(np.abs(periods - FRAME_US) <= FRAME_US // 100), f"servo {servo} frame periods {periods.min()}..{periods.max()}"
    frames = FrameBuilder().add(pulses)
    measured, expected = segments(frames), expected_segments(move, start_us)
    assert same_segments(measured, expected), f"measured {measured}\nexpected {expected}"


def test_stop_mid_gait_halts_within_one_frame(clean):
    twin = clean
    result = {}
    mover = threading.Thread(target=lambda: result.update(zip(("code", "body", "r"),
                                                              get(twin, "move/-60/0/0/0/100/3"))))
    t0 = twin.rig.time_us()
    mover.start()
    deadline = time.monotonic() + 10
    while True:                                       # wait until the legs are clearly moving
        moving = [p for p in twin.rig.servo_trace(t0).pulses if p.servo == 1]
        if len({p.width_us for p in moving}) > 10:
            break
        assert time.monotonic() < deadline, "MOVE did not start"
        time.sleep(0.05)
    wall_a, sim_a = time.monotonic(), twin.rig.time_us()
    code, body, _ = get(twin, "stop")
    wall_b, sim_b = time.monotonic(), twin.rig.time_us()
    assert code == 200 and body == {"stop": True, "was": "moving"}, body
    mover.join(15)
    assert result["code"] == 200 and result["body"]["stopped"] is True and result["body"]["done"] < 3, result
    delivered = [w for w, _, data in twin.shell.daemon.deliveries if b"stop" in data.lower() and wall_a <= w <= wall_b]
    assert delivered, "STOP was not seen going to the sketch"
    rate = (sim_b - sim_a) / (wall_b - wall_a)
    stop_sim = sim_a + (delivered[-1] - wall_a) * rate
    sim_wait(twin, 15 * FRAME_US)                   # the hold below needs 10 frames past the last change
    frames = FrameBuilder().add(trace_since(twin, t0))
    changes = [t for (t, us), (_, prev) in zip(frames[1:], frames)
               if max(abs(a - b) for a, b in zip(us, prev)) > JITTER_US]
    last_change_us = changes[-1] * 1e6
    print(f"STOP: last servo change {(last_change_us - stop_sim) / 1e3:.1f} ms after the line reached the sketch")
    # NOTE: one frame (20 ms) plus 5 ms for the wall→simulated mapping of the delivery time and the UART bytes
    assert last_change_us <= stop_sim + FRAME_US + 5000, (last_change_us - stop_sim)
    assert frames[-1][0] * 1e6 > last_change_us + 10 * FRAME_US   # then it holds, frame after frame


def test_true_pose_changes_as_the_gait_model_says(clean):
    twin = clean
    crawler = Crawler.connect(twin.url, password=twin.password, timeout=10)
    try:
        for move, how in (((-60, 0, 0, 0, 100, 1), "requests"), ((0, 60, -60, 0, 100, 1), "sdk")):
            start_us = current_widths(twin)
            before = np.array(twin.world.true_pose)
            if how == "requests":
                code, body, _ = get(twin, "move/" + "/".join(map(str, move)))
                assert code == 200 and body["done"] == 1, body
            else:
                result = crawler.move(*move)
                assert result.done == 1 and not result.stopped
            after = np.array(twin.world.wait_idle())
            expected = kinematics.compose(before, kinematics.gait_displacement(gait.commanded_trace(move, start_us)))
            assert np.allclose(after[:2], expected[:2], atol=0.002), (after, expected)
            assert abs(kinematics.wrap(after[2] - expected[2])) < 0.01
            assert not np.allclose(after, before)
    finally:
        crawler.close()


def test_unpowered_servos_pulse_but_the_crawler_stays(clean):
    twin = clean
    twin.rig.fault("servo_unpowered", True)
    t0 = twin.rig.time_us()
    before = twin.world.true_pose
    code, body, _ = get(twin, "move/-60/0/0/0/100/1")
    assert code == 200 and body["done"] == 1
    pulses = trace_since(twin, t0)
    assert pulses and not any(p.powered for p in pulses)
    assert len({p.width_us for p in pulses if p.servo == 1}) > 10    # the firmware did drive the pins
    twin.world.wait_idle()
    assert twin.world.true_pose == before


def test_a_scan_right_after_a_move_sees_the_pose_the_move_ended_at(clean):
    """The REST front brings the world up to date before each command reaches the sketch: no poll behind."""
    twin = clean
    crawler = Crawler.connect(twin.url, password=twin.password, timeout=10)
    try:
        crawler.move(-60, 0, 0, 0, 100, 1)
        code, body, _ = get(twin, "status")
        assert code == 200, body
        at_next_command = twin.world.true_pose
        assert np.allclose(at_next_command, twin.world.wait_idle(), atol=1e-12)
    finally:
        crawler.close()


def test_one_seed_one_walk_twin_after_twin(fresh_twin):
    """Two twins with the same seed, motion noise and sonar noise: the same noise draws, so the same true path and
    scans up to the firmware's timing (a command lands at another phase of the 20 ms servo frame; under 1 mm).
    Other draws would differ by about 1.4° per turn and 2 mm per step."""
    runs = []
    for _ in range(2):
        twin = fresh_twin(seed=5, motion_noise=(1e-4, 2e-3), sonar_noise_mm=2.0)
        crawler = Crawler.connect(twin.url, password=twin.password, timeout=10)
        try:
            scans = []
            for name in ("forward", "forward", "turn_left"):
                crawler.walk(name)
                scans.append([r.value for r in crawler.scan(readings=3)])
            runs.append((twin.world.true_pose, scans))
            start = tuple(float(v) for v in twin.world.scene.start)
        finally:
            crawler.close()
        twin.stop()
    (pose_a, scans_a), (pose_b, scans_b) = runs
    assert math.dist(pose_a[:2], pose_b[:2]) < 0.001 and abs(kinematics.wrap(pose_a[2] - pose_b[2])) < 0.002
    assert np.allclose(np.array(scans_a, dtype=float), np.array(scans_b, dtype=float), atol=0.003)
    assert math.dist(pose_a[:2], start[:2]) > 0.03 and None not in scans_a[0]
