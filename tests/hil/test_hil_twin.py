"""The twin as a whole: `crawler twin` serves until interrupted, and stopping leaves nothing behind."""

import os
import signal
import subprocess
import time

import requests

from hil_helpers import AUTH, status, twin_process
from isas_crawler.twin.rig import RigError


def test_stop_leaves_no_process_or_thread(fresh_twin):
    twin = fresh_twin()
    pid = twin.rig._proc.pid
    threads = [twin.shell._thread, twin.rest._thread, twin.world._thread, twin.rig._reader]
    assert all(t.is_alive() for t in threads)
    twin.stop()
    try:
        os.kill(pid, 0)
        alive = True
    except ProcessLookupError:
        alive = False
    assert not alive
    assert not [t.name for t in threads if t.is_alive()]
    twin.stop()                                       # twice is harmless


def test_crawler_twin_cli_prints_the_url_serves_and_stops_on_ctrl_c():
    with twin_process() as proc:
        first = proc.stdout.readline()
        if not first:
            proc.wait(10)
            raise AssertionError(f"crawler twin printed nothing; stderr: {proc.stderr.read()}")
        assert first.startswith("REST http://127.0.0.1:") and first.rstrip().endswith("/arduino/"), first
        url = first.split()[1]
        r = requests.get(url + "status", auth=AUTH, timeout=15)
        assert r.status_code == 200 and "up_ms" in r.json()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(15) == 0


def test_a_reset_after_a_minute_of_uptime_is_back_within_a_second(clean):
    """Issue 15: simavr 1.6's avr_reset keeps avr->cycle; the rig's clock once counted the time before a reset twice,
    and the pacing then stalled the firmware for as long as it had been up. The shared twin has run the suite
    before this test (minutes of simulated time); run alone, the test first waits for its minute."""
    twin = clean
    deadline = time.monotonic() + 900
    while twin.rig.time_us() < 60_000_000:
        assert time.monotonic() < deadline, "the twin did not reach a minute of simulated time"
        time.sleep(0.5)
    before_us, after = twin.rig.time_us(), time.monotonic()
    twin.rig.reset()
    reset_us = int(twin.rig.wait_event("reset", after=after, cause="command")["t_us"])
    assert reset_us - before_us < 100_000, "the reset's time counts the uptime twice"
    first = None
    while first is None:                              # the firmware runs again: its first servo frame
        assert time.monotonic() < deadline + 60, "no servo pulse after the reset"
        first = next(iter(twin.rig.servo_trace(reset_us).pulses), None)
        time.sleep(0.05)
    assert first.t_us - reset_us < 1_000_000, f"first pulse {first.t_us - reset_us} us after the reset"
    twin.wait_ready(60)                               # the Linux side brings the Bridge back
    state = status(twin)
    since_reset_ms = (twin.rig.time_us() - reset_us) / 1000
    assert state["reset"] == "power" and state["up_ms"] <= since_reset_ms + 50, (state, since_reset_ms)


def test_the_rigs_flash_takes_the_firmware_as_intel_hex_and_refuses_a_corrupt_one(fresh_twin, tmp_path):
    """What run-avrdude and the USB bootloader build on (rig flash_load): the same firmware as Intel HEX replaces the
    ELF and comes back up behind the Bridge; a corrupt image is refused and the old firmware never stops."""
    twin = fresh_twin()
    image = tmp_path / "firmware.hex"
    subprocess.run(["avr-objcopy", "-O", "ihex", "-R", ".eeprom", str(twin.rig.firmware), str(image)], check=True)
    lines = image.read_text().splitlines()
    bad = tmp_path / "corrupt.hex"
    bad.write_text("\n".join(lines[:5] + [lines[5][:-2] + ("00" if lines[5][-2:] != "00" else "01")] + lines[6:]) + "\n")
    up_before = status(twin)["up_ms"]
    try:
        twin.rig.flash_load(bad)
        raise AssertionError("a corrupt image was taken")
    except RigError as exc:
        assert exc.reason == "image" and "line 6: checksum" in str(exc), exc
    assert twin.rig.resets() == [] and status(twin)["up_ms"] > up_before      # the old firmware ran on
    crc_elf = twin.rig.flash_info()["crc32"]
    after = time.monotonic()
    loaded = twin.rig.flash_load(image)
    assert loaded["crc32"] == crc_elf                  # the same bytes as the ELF's: objcopy and the loader agree
    twin.rig.wait_event("reset", after=after, cause="flash", timeout=10)
    twin.wait_ready(60)
    state = status(twin)
    assert state["reset"] == "external", state          # run-avrdude pulses RESET: EXTRF
    assert twin.rig.flash_info()["image"] == "firmware.hex"
    assert twin.rig.stack()["heap_start"] == "unknown" and twin.rig.stack_free() >= 256
