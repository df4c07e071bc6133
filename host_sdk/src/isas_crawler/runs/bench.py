"""What the physical world costs, for `make bench`: `crawler sim` and `crawler demo` in the ideal and the physical
world (physics.py), in one run, and their ratio (issue 13's bound: at most 1.5x slower).

    python -m isas_crawler.runs.bench [--json] [--demo-steps K] [--particles N]

`crawler sim`: the default route with 1,000 particles, no figures, the median of `repeats` runs per world
(after one warm-up run, so the SLAM kernels' compile or cache load is not in the first). The demo: its first
`demo_steps` motions through the firmware in the twin at the demo's speed, per world, the walk's wall time per
step (the twin's start-up left out). The worlds alternate, so a change in the machine's load falls on both.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

SIM_PARTICLES = 1000
DEMO_STEPS = 12


def _sim_s(scene, names, particles, physics, seed=0) -> float:
    from .headless import simulate
    t0 = time.monotonic()
    simulate(scene, names, particles, seed, out=None, figures=False, physics=physics)
    return time.monotonic() - t0


def _demo_s_per_step(steps, particles, physics) -> float:
    from .demo import run_demo
    with tempfile.TemporaryDirectory(prefix="isas-bench-demo-") as out, open(os.devnull, "w") as quiet:
        metrics = run_demo(out=out, particles=particles, steps=steps, physics=physics, say=lambda text: None,
                           progress_stream=quiet)
    if metrics.get("failure"):
        raise RuntimeError(f"the demo failed: {metrics['failure']}")
    return metrics["walk_s"] / max(metrics["steps"], 1)


def run(particles=SIM_PARTICLES, repeats=3, demo_steps=DEMO_STEPS, demo=True):
    """(table rows [(name, value, reference)], results dict)."""
    from ..physics import Physics
    from ..sim import default_scene_path, load_route, load_scene
    from .demo import default_route_path
    scene_path = default_scene_path()
    scene, names = load_scene(scene_path), load_route(default_route_path(scene_path))
    worlds = {"ideal": Physics.ideal(), "physical": Physics()}
    _sim_s(scene, names[:5], particles, worlds["ideal"])  # warm-up: the kernels' compile or cache load
    sim = {k: [] for k in worlds}
    for _ in range(repeats):
        for kind, physics in worlds.items():
            sim[kind].append(_sim_s(scene, names, particles, physics))
    results = {"sim": {k: {"median_s": statistics.median(v), "runs_s": v} for k, v in sim.items()},
               "sim_route_steps": len(names), "particles": particles}
    results["sim"]["ratio"] = results["sim"]["physical"]["median_s"] / results["sim"]["ideal"]["median_s"]
    rows = [(f"crawler sim, {kind} world", f"{results['sim'][kind]['median_s']:.2f} s",
             f"{len(names)} steps, {particles} particles, median of {repeats}") for kind in worlds]
    rows.append(("crawler sim, physical / ideal", f"{results['sim']['ratio']:.2f}x", "goal <= 1.5x (issue 13)"))
    if demo:
        per_step = {kind: _demo_s_per_step(demo_steps, particles, physics) for kind, physics in worlds.items()}
        results["demo"] = {"steps": demo_steps, **{k: {"s_per_step": v} for k, v in per_step.items()},
                           "ratio": per_step["physical"] / per_step["ideal"]}
        rows += [(f"demo, {kind} world", f"{per_step[kind]:.2f} s/step",
                  f"first {demo_steps} motions through the twin, {particles} particles") for kind in worlds]
        rows.append(("demo, physical / ideal", f"{results['demo']['ratio']:.2f}x", "goal <= 1.5x (issue 13)"))
    return rows, results


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m isas_crawler.runs.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--particles", type=int, default=SIM_PARTICLES)
    parser.add_argument("--repeats", type=int, default=3, help="crawler sim runs per world")
    parser.add_argument("--demo-steps", type=int, default=DEMO_STEPS, help="demo motions per world (0: no demo)")
    args = parser.parse_args(argv)
    from ..twin.bench import print_results
    rows, results = run(args.particles, args.repeats, args.demo_steps, demo=args.demo_steps > 0)
    print_results(rows, results, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
