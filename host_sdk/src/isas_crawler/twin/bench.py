"""Twin benchmarks for `make bench`: rig speed (simulated/wall) free-running and paced, REST round trips, stack.

    python -m isas_crawler.twin.bench [--json] [--firmware ELF]

Figures are measured here and now on this machine. The stack headroom comes from the last HIL run
(out/hil/stack.json, written by tests/hil); it is reported as missing when the suite has not run.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from ..checkout import OUT_DIR

STACK_FILE = OUT_DIR / "hil" / "stack.json"


def _speed(firmware, speed, seconds):
    from .runner import Twin
    with Twin(firmware=firmware, speed=speed, motion_noise=(0.0, 0.0)) as twin:
        sim0, wall0 = twin.rig.time_us(), time.monotonic()
        time.sleep(seconds)
        sim1, wall1 = twin.rig.time_us(), time.monotonic()
        return (sim1 - sim0) / 1e6 / (wall1 - wall0)


def _round_trips(firmware, commands, repeats):
    from .runner import Twin
    out = {}
    with Twin(firmware=firmware, speed=1.0, motion_noise=(0.0, 0.0)) as twin:
        for command in commands:
            times = []
            for _ in range(repeats):
                start = time.monotonic()
                status, body = twin.get(command)
                times.append(time.monotonic() - start)
                if status != 200:
                    raise RuntimeError(f"{command}: HTTP {status} {body[:80]!r}")
            out[command] = {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times),
                            "n": repeats}
    return out


def run(firmware=None, seconds=3.0, repeats=10):
    """(table rows [(name, value, reference)], results dict)."""
    results = {"speed_free": _speed(firmware, 0.0, seconds), "speed_paced": _speed(firmware, 1.0, seconds)}
    results["rest"] = _round_trips(firmware, ("us/0/1", "us/0/10"), repeats)
    stack = json.loads(STACK_FILE.read_text()) if STACK_FILE.is_file() else None
    results["hil_stack"] = stack
    rows = [("twin speed, free-running", f"{results['speed_free']:.2f}x", "simulated s per wall s (rig --speed 0)"),
            ("twin speed, paced", f"{results['speed_paced']:.3f}x", "target 1 (rig --speed 1)")]
    for command, r in results["rest"].items():
        rows.append((f"REST round trip {command.upper().replace('/', ',')}", f"{r['median_s'] * 1e3:.1f} ms",
                     f"median of {r['n']}, {r['min_s'] * 1e3:.1f}..{r['max_s'] * 1e3:.1f} ms, paced"))
    if stack and stack.get("stack_free_min_bytes") is not None:
        rows.append(("firmware stack headroom (HIL suite)", f"{stack['stack_free_min_bytes']} B",
                     f"lowest of {stack['twins']} twins; goal >= 256 B"))
    else:
        rows.append(("firmware stack headroom (HIL suite)", "not measured", "run tests/hil first"))
    return rows, results


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m isas_crawler.twin.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--firmware", metavar="ELF")
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per speed measurement")
    args = parser.parse_args(argv)
    rows, results = run(Path(args.firmware) if args.firmware else None, args.seconds)
    print_results(rows, results, args.json)
    return 0


def print_results(rows, results, as_json=False):
    """A benchmark's results: one JSON object, or its rows (name, value, reference) as a table."""
    if as_json:
        print(json.dumps(results, indent=2))
    else:
        width = max(len(r[0]) for r in rows)
        for name, value, ref in rows:
            print(f"{name:{width}s}  {value:>14s}  {ref}")


if __name__ == "__main__":
    sys.exit(main())
