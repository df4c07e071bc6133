#!/usr/bin/env python3
"""`make bench`: the project's benchmarks in one table, and out/bench.json.

Figures are measured here and now; ratios are taken within this one run (the machines are noisy).
"""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "bench.json"


def firmware_size():
    rows = json.loads(subprocess.run([sys.executable, str(ROOT / "tools" / "firmware_size.py"), "--json"],
                                     check=True, capture_output=True, text=True).stdout)
    return [(f"firmware {r['what']}", f"{r['bytes']} B", f"goal {r['goal']} B, limit {r['limit']} B") for r in rows], rows


def main():
    table, results = [], {}
    rows, results["firmware_size"] = firmware_size()
    table += rows
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2) + "\n")
    width = max(len(r[0]) for r in table)
    print(f"{'benchmark':{width}s}  {'value':>14s}  reference")
    for name, value, ref in table:
        print(f"{name:{width}s}  {value:>14s}  {ref}")
    print(f"written: {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
