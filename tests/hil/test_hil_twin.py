"""The twin as a whole: `crawler twin` serves until interrupted, and stopping leaves nothing behind."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import requests

from hil_helpers import AUTH, SPEED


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
    script = Path(sys.executable).with_name("crawler")        # the SDK's console script calls twin.cli.register
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "isas_crawler.twin.cli"]
    cmd += ["twin", "--speed", str(SPEED)]
    if os.environ.get("ISAS_HIL_FIRMWARE"):
        cmd += ["--firmware", os.environ["ISAS_HIL_FIRMWARE"]]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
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
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
        proc.stderr.close()
