#!/usr/bin/env python3
"""Twin speed benchmark: simulated time / wall time of the real firmware in the rig, free-running and paced.

The firmware runs with its link up (the minimal Bridge half of firmware_smoke.py answers it) and idles in its
main loop: accept polls every 20 ms, servo frames at 50 Hz. Prints one JSON object.
Usage: bench_speed.py [--rig PATH] [--seconds S] FIRMWARE.elf
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from firmware_smoke import ROOT, MiniBridge  # noqa: E402
from rigclient import Rig, RigError  # noqa: E402


def measure(rig_path, elf, speed, seconds):
    with Rig(rig_path, elf, "--speed", speed, timeout=seconds + 60) as r:
        b = MiniBridge(r)
        b.serve(lambda: any(p[:1] == b"N" for p in b.packets), 30)
        f0 = r.fields(r.cmd("speed"))
        end = time.monotonic() + seconds
        try:
            b.serve(lambda: time.monotonic() > end, seconds + 5)
        except RigError:
            pass        # the last packet wait may run past the end; the measurement is below
        f1 = r.fields(r.cmd("speed"))
        sim = int(f1["sim_us"]) - int(f0["sim_us"])
        wall = int(f1["wall_us"]) - int(f0["wall_us"])
        assert not [e for e in r.events if "crash" in e or "reset" in e], r.events
        return {"speed": float(speed), "sim_s": sim / 1e6, "wall_s": wall / 1e6, "ratio": sim / wall}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default=os.path.join(ROOT, "build", "hil", "crawler-rig"))
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("elf")
    a = ap.parse_args()
    if not os.path.exists(a.elf):
        sys.exit("bench_speed: no firmware ELF at %s" % a.elf)
    free = measure(a.rig, a.elf, "0", a.seconds)
    paced = measure(a.rig, a.elf, "1", a.seconds)
    print(json.dumps({"benchmark": "twin_speed", "free_running": free, "paced": paced,
                      "load_avg_1min": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
