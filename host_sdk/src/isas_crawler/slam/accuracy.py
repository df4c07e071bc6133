"""The accuracy table of docs/slam.md: medians over seeds of the simulated experiment (experiment.py).

    python -m isas_crawler.slam.accuracy [--seeds 10] [--particles 1,1000] [--json FILE]
    python -m isas_crawler.slam.accuracy --prior-maps [--seeds 10]   (localisation against mapping, 1,000 particles)
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from .experiment import PRIOR_MAPS, run_experiment

COLUMNS = ("final_error_m", "max_error_m", "mean_error_m", "path_max_error_m", "map_accuracy", "map_wall_recall")


def configurations(particles=(1, 1000), heading_deg=10.0):
    """(particles, likelihood, unknown heading rad); one particle has no weights, so no likelihood to compare."""
    out = []
    for h in (None, math.radians(heading_deg)):
        for n in particles:
            for lk in (("sonar",) if n == 1 else ("sonar", "heuristic")):
                out.append((n, lk, h))
    return out


def run(seeds=10, particles=(1, 1000), heading_deg=10.0, progress=None):
    progress = progress or (lambda m: print(m, file=sys.stderr, flush=True))
    rows = []
    for n, lk, h in configurations(particles, heading_deg):
        t0 = time.perf_counter()
        per_seed = [run_experiment(particles=n, seed=s, likelihood=lk, unknown_heading=h).metrics
                    for s in range(seeds)]
        row = {"particles": n, "likelihood": lk if n > 1 else "-", "start_heading": "known" if h is None
               else f"+-{heading_deg:g} deg", "seeds": seeds, "steps": per_seed[0]["steps"]}
        for c in COLUMNS:
            vals = np.array([m[c] for m in per_seed])
            row[c] = float(np.median(vals))
            row[c + "_worst"] = float(vals.min() if c.startswith("map") else vals.max())
        rows.append(row)
        progress(f"accuracy: {n} particles, {row['likelihood']}, heading {row['start_heading']}: final "
                 f"{row['final_error_m'] * 100:.1f} cm, max {row['max_error_m'] * 100:.1f} cm "
                 f"({time.perf_counter() - t0:.0f} s)")
    return rows


def run_prior_maps(seeds=10, particles=1000, progress=None):
    """The experiment with the scene given to the filter beforehand (experiment.set_prior_map): how far the error
    comes from building the map rather than from locating the crawler in it. Rows: no prior, then PRIOR_MAPS."""
    progress = progress or (lambda m: print(m, file=sys.stderr, flush=True))
    rows = []
    for prior in (None,) + PRIOR_MAPS:
        per_seed = [run_experiment(particles=particles, seed=s, prior_map=prior).metrics for s in range(seeds)]
        row = {"prior_map": prior or "none (the real run)", "particles": particles, "seeds": seeds}
        for c in ("final_error_m", "max_error_m", "mean_error_m"):
            row[c] = float(np.median([m[c] for m in per_seed]))
        rows.append(row)
        progress(f"accuracy: prior map {row['prior_map']}: max {row['max_error_m'] * 100:.1f} cm")
    return rows


def prior_table(rows) -> str:
    lines = ["| map given beforehand | final error (cm) | max error (cm) | mean error (cm) |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['prior_map']} | {r['final_error_m'] * 100:.1f} | {r['max_error_m'] * 100:.1f} | "
                     f"{r['mean_error_m'] * 100:.1f} |")
    return "\n".join(lines)


def table(rows) -> str:
    head = ("| particles | likelihood | start heading | final error (cm) | max error (cm) | mean error (cm) | "
            "max error of the final path (cm) | map cells right | walls found |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append(f"| {r['particles']} | {r['likelihood']} | {r['start_heading']} | "
                     f"{r['final_error_m'] * 100:.1f} | {r['max_error_m'] * 100:.1f} | {r['mean_error_m'] * 100:.1f} | "
                     f"{r['path_max_error_m'] * 100:.1f} | {r['map_accuracy'] * 100:.1f} % | "
                     f"{r['map_wall_recall'] * 100:.0f} % |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isas_crawler.slam.accuracy", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--particles", default="1,1000", help="particle counts (default 1,1000)")
    ap.add_argument("--heading-deg", type=float, default=10.0, help="unknown start heading, +- degrees")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    ap.add_argument("--prior-maps", action="store_true",
                    help="instead: 1,000 particles given the scene's map beforehand (truth, walls, free) against none")
    a = ap.parse_args(argv)
    try:
        counts = tuple(int(v) for v in a.particles.split(","))
    except ValueError:
        ap.error(f"--particles: expected counts like 1,1000, got {a.particles!r}")
    if a.seeds < 1 or min(counts) < 1:
        ap.error("--seeds and particle counts must be >= 1")
    if a.prior_maps:
        rows = run_prior_maps(a.seeds)
        print(prior_table(rows))
    else:
        rows = run(a.seeds, counts, a.heading_deg)
        print(table(rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
