"""Link faults put on the line by the Linux side; the firmware must recover by itself.

Every command here is a counted `US,s,n`: the rig counts the pings, so a command executed twice, or a success
reply for a command that never ran, shows up as a wrong count.
"""

import random
import threading
import time

import pytest
import requests

from hil_helpers import (AUTH, SPEED, close_twin, current_widths, expected_segments, make_twin, pings, same_segments,
                         segments, sim_wait, trace_since)
from isas_crawler.twin.world import FrameBuilder

RECOVERY_S = 60.0


@pytest.fixture(scope="module")
def link_twin():
    made = make_twin()
    yield made
    close_twin(made)


def counted_us(twin, sensor, n, timeout=30):
    """One US over REST; (HTTP status or None on a client timeout, pings it caused). Asserts the two agree.

    A success reply is a 200 carrying the command's JSON object. A 200 with an empty body is what LuCI makes of a
    socket closed without a word (the daemon died mid-request); it is no success, and the SDK treats it as an error.
    """
    before = pings(twin)[sensor]
    try:
        r = requests.get(f"{twin.url}/arduino/us/{sensor}/{n}", auth=AUTH, timeout=timeout)
        code = r.status_code
    except requests.RequestException:
        r, code = None, None
    sim_wait(twin, int(0.2e6 * SPEED))               # a command still running would ping on (simulated time)
    done = pings(twin)[sensor] - before
    assert done in (0, n), f"US,{sensor},{n} pinged {done} times (HTTP {code})"
    success = code == 200 and r.content.strip().startswith(b"{")
    if success:
        assert done == n and len(r.json()["mm"]) == n, f"success reply {r.text!r} for a command that ran {done} times"
    elif code == 200:
        assert r.content == b"", f"200 with a body that is not a reply: {r.content!r}"
    return (200 if success else code if code != 200 else "200-empty"), done


def running_daemon(twin, timeout=RECOVERY_S):
    """The bridge daemon on the tty now (waiting while the firmware restarts it)."""
    deadline = time.monotonic() + timeout
    while twin.shell.daemon is None:
        assert time.monotonic() < deadline, "no bridge daemon running"
        time.sleep(0.05)
    return twin.shell.daemon


def recover(twin, timeout=RECOVERY_S):
    """Counted commands until one succeeds; the seconds it took."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        code, _ = counted_us(twin, 0, 2, timeout=15)
        if code == 200:
            return time.monotonic() - start
        time.sleep(0.2)
    raise AssertionError(f"firmware link did not recover within {timeout} s")


def answered_after(twin, timeout=RECOVERY_S):
    """Wait until the firmware answers a STATUS over REST: the sketch takes one connection at a time, in order, so
    every request sent before it has then run or been dropped."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if requests.get(f"{twin.url}/arduino/status", auth=AUTH, timeout=15).status_code == 200:
                return
        except requests.RequestException:
            pass
        assert time.monotonic() < deadline, f"no STATUS answered within {timeout} s"
        time.sleep(0.2)


def link_stats(twin):
    r = requests.get(f"{twin.url}/arduino/status", auth=AUTH, timeout=15)
    assert r.status_code == 200
    return r.json()


def test_garbage_bytes_on_the_line(link_twin):
    twin = link_twin
    rng = random.Random(1)
    stop = threading.Event()

    def noise():
        while not stop.wait(0.07):
            daemon = twin.shell.daemon
            if daemon is not None:
                daemon.inject_garbage(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 24))) + b"\xff")

    thread = threading.Thread(target=noise)
    thread.start()
    try:
        codes = [counted_us(twin, s % 4, 3)[0] for s in range(8)]
    finally:
        stop.set()
        thread.join(2)
    recover(twin)
    assert codes.count(200) >= 1, codes
    assert link_stats(twin)["link"]["up"] is True


def test_crc_corrupted_packets_both_ways(link_twin):
    twin = link_twin
    for count in (1, 3, 8):
        running_daemon(twin).corrupt_next_replies(count)
        code, done = counted_us(twin, 1, 2)
        recover(twin)
    for count in (1, 4):
        running_daemon(twin).corrupt_next_requests(count)
        counted_us(twin, 2, 2)
        recover(twin)
    before = link_stats(twin)["link"]
    running_daemon(twin).corrupt_next_replies(60)        # more than the firmware's retries: it restarts the link
    counted_us(twin, 2, 2)
    recover(twin)
    after = link_stats(twin)["link"]
    assert after["up"] and after["crc"] + after["retry"] > before["crc"] + before["retry"]


def test_a_move_under_corrupted_packets_runs_once(link_twin):
    twin = link_twin
    move = (-60, 0, 0, 0, 100, 1)
    t0, start_us = twin.rig.time_us(), current_widths(twin)
    daemon = running_daemon(twin)
    daemon.corrupt_next_replies(3)
    daemon.corrupt_next_requests(3)
    r = requests.get(f"{twin.url}/arduino/move/" + "/".join(map(str, move)), auth=AUTH, timeout=30)
    time.sleep(0.3)
    measured = segments(FrameBuilder().add(trace_since(twin, t0)))
    if r.status_code == 200 and r.content.strip().startswith(b"{"):
        assert r.json()["done"] == 1
        assert same_segments(measured, expected_segments(move, start_us)), measured
    else:                                             # not run, or run once and the reply lost
        assert measured == [] or same_segments(measured, expected_segments(move, start_us)), measured
    recover(twin)


@pytest.mark.parametrize("how", ["restart", "kill"])
def test_bridge_daemon_restart(link_twin, how):
    twin = link_twin
    restarts = link_stats(twin)["link"]["restart"]
    runs = len(twin.shell.bridge_exits)
    (twin.shell.restart_bridge if how == "restart" else twin.shell.kill_bridge)()
    counted_us(twin, 3, 2, timeout=10)
    recover(twin)
    assert len(twin.shell.bridge_exits) > runs
    assert link_stats(twin)["link"]["restart"] > restarts


@pytest.mark.parametrize("silent_s", [1.5, 8.0])
def test_linux_side_silent_for_a_while(link_twin, silent_s):
    twin = link_twin
    result = {}
    before = pings(twin)[0]
    caller = threading.Thread(target=lambda: result.setdefault("r", counted_us(twin, 0, 3)))
    running_daemon(twin).go_silent(silent_s)
    caller.start()
    caller.join(60)
    assert "r" in result
    if result["r"][0] != 200:
        answered_after(twin)  # a US whose request timed out may still run when the link is back (docs/sdk.md)
    assert pings(twin)[0] - before in (0, 3)  # ... once or not at all, never in part
    recover(twin)
    assert twin.rig.resets() == [] and twin.rig.crashes() == []
