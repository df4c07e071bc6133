"""Helpers of the HIL tests: starting and stopping twins, REST calls with the twin's credentials, rig counters."""

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

import requests

from isas_crawler import gait, limits, sim
from isas_crawler.calibration import FIRMWARE_SERVOS
from isas_crawler.physics import Physics
from isas_crawler.twin import Twin

AUTH = ("root", "arduino")
ROOT = Path(__file__).resolve().parents[2]
SPEED = float(os.environ.get("ISAS_HIL_SPEED", "2"))
STACK_FILE = ROOT / "out" / "hil" / "stack.json"
STACK = {"stack_free_min_bytes": None, "twins": 0, "twin_start_s": [], "speed": SPEED}


def make_twin(**kwargs):
    # the ideal world (physics.Physics.ideal()): exact ranges and the plain random walk these tests compute with;
    # test_hil_physics.py runs the physical world
    args = dict(scene=sim.default_scene_path(), speed=SPEED, seed=0, motion_noise=(0.0, 0.0), sonar_noise_mm=0.0,
                firmware=os.environ.get("ISAS_HIL_FIRMWARE") or None, physics=Physics.ideal())
    args.update(kwargs)
    start = time.monotonic()
    twin = Twin(**args).start()
    STACK["twin_start_s"].append(round(time.monotonic() - start, 2))
    return twin


def close_twin(twin):
    if twin.rig is not None and twin.rig.running:
        free = twin.rig.stack_free()
        low = STACK["stack_free_min_bytes"]
        STACK["stack_free_min_bytes"] = free if low is None else min(low, free)
        STACK["twins"] += 1
    twin.stop()


@contextlib.contextmanager
def twin_process(*options):
    """`crawler twin --speed SPEED [--firmware $ISAS_HIL_FIRMWARE] OPTIONS` as a process with text pipes; killed
    and its pipes closed on the way out, whatever the test did with it."""
    script = Path(sys.executable).with_name("crawler")        # the SDK's console script calls twin.cli.register
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "isas_crawler.twin.cli"]
    cmd += ["twin", "--speed", str(SPEED)]
    if os.environ.get("ISAS_HIL_FIRMWARE"):
        cmd += ["--firmware", os.environ["ISAS_HIL_FIRMWARE"]]
    proc = subprocess.Popen(cmd + list(options), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()


def sim_wait(twin, us, timeout=30.0):
    """Wait until the twin's firmware has run `us` µs of simulated time from now. Simulated, not wall time: a
    loaded machine runs the twin slower than its speed, and a wall-time sleep then reads the firmware too early."""
    end = twin.rig.time_us() + us
    deadline = time.monotonic() + timeout
    while twin.rig.time_us() < end:
        assert time.monotonic() < deadline, "the twin's simulated time stopped"
        time.sleep(0.02)


def settled(twin, timeout=30.0):
    """Wait until the firmware has run past the yaw sum's settling after the last gait: twice the settling
    (limits.IMU_YAW_SETTLE_MS) in simulated time from now (a MOVE's reply comes at the gait's end)."""
    sim_wait(twin, 2 * limits.IMU_YAW_SETTLE_MS * 1000, timeout)


def get(twin, command, auth=AUTH, timeout=30):
    """requests.get of /arduino/<command> on the twin; (status, decoded JSON or None, response)."""
    r = requests.get(f"{twin.url}/arduino/{command}", auth=auth, timeout=timeout)
    try:
        body = r.json()
    except ValueError:
        body = None
    return r.status_code, body, r


def status(twin):
    code, body, _ = get(twin, "status")
    assert code == 200, body
    return body


def pings(twin):
    """Pings started per sensor, as the rig counted them."""
    return [int(v) for v in twin.rig.sonar()["pings"].split(",")]


# --- servo traces (config.h is the one source of the limits, through the generated isas_crawler.limits)
FRAME_US = limits.SERVO_FRAME_US
RAMP_US = limits.SERVO_MAX_SPEED_US_PER_FRAME
LIMITS = [(s.min_us, s.max_us) for s in FIRMWARE_SERVOS]
JITTER_US = 1            # NOTE: the firmware's pulses vary by ±1 µs (ISR entry); the servos cannot tell


def trace_since(twin, since_us):
    """All pulses after since_us (following `next` when the rig cuts a reply)."""
    pulses = []
    while True:
        trace = twin.rig.servo_trace(since_us)
        assert not trace.lost, "servo trace ring overflowed"
        pulses += trace.pulses
        if len(trace.pulses) < 2048:
            return pulses
        since_us = trace.next_us


def segments(frames):
    """Servo motions in order, as [{servo: final width}]: one entry per gait step.

    Each servo's changes (beyond JITTER_US: the rig times edges to 1/16 µs and rounds to 1 µs) form runs, a run
    being changes in one direction at most two frames apart. Runs that overlap by more than one frame are one step
    (front and back feet move together); a run starting in the frame where the previous one ends is the next step,
    since the firmware may take up a new target between two servos' pulses of one frame.
    """
    runs = []
    for i in range(4):
        ref, run = frames[0][1][i], None
        for k, (_, us) in enumerate(frames):
            if abs(us[i] - ref) <= JITTER_US:
                continue
            up = us[i] > ref
            if run is not None and run["up"] == up and k - run["last"] <= 2:
                run.update(last=k, final=us[i])
            else:
                run = {"servo": i, "up": up, "first": k, "last": k, "final": us[i]}
                runs.append(run)
            ref = us[i]
    steps, last = [], None
    for run in sorted(runs, key=lambda r: (r["first"], r["servo"])):
        if steps and run["first"] < last and run["servo"] not in steps[-1]:
            steps[-1][run["servo"]] = run["final"]
            last = max(last, run["last"])
        else:
            steps.append({run["servo"]: run["final"]})
            last = run["last"]
    return steps


def same_segments(measured, expected):
    return len(measured) == len(expected) and all(
        m.keys() == e.keys() and all(abs(m[i] - e[i]) <= JITTER_US for i in m) for m, e in zip(measured, expected))


def expected_segments(move, start_us):
    """The same for docs/protocol.md's gait as the SDK writes it (gait.commanded_trace), from the same start."""
    return segments(gait.commanded_trace(move, start_us))


def current_widths(twin):
    """Each servo's last pulse width (rig `servo`: ch:width_us:period_us:count:powered)."""
    tokens = twin.rig.command("servo").tokens
    return [int(t.split(":")[1]) for t in tokens if t.count(":") == 4][:4]
