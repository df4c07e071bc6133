"""The accuracy table of docs/slam.md: medians over seeds of the simulated experiment (experiment.py).

    python -m isas_crawler.slam.accuracy [--seeds 10] [--first-seed 0] [--jobs N | --scheduler ADDRESS]
                                         [--particles 1,1000] [--gyro] [--model FIELD=VALUE ...] [--json FILE]
    python -m isas_crawler.slam.accuracy --prior-maps [--seeds 10]   (localisation against mapping, 1,000 particles,
                                                                       and whether the filter's belief is honest)
    python -m isas_crawler.slam.accuracy --worlds [--seeds 10] [--scenes table,slanted,gap,alcove] [--physics-off E,..]
                                         [--world-kinds "ideal;ideal, gyro;physical;physical, gyro"]
                                         (the ideal world against the physical one, side by side, each without the
                                         gyro, with it, and with it calibrated first (`crawler calibrate gyro` in
                                         the world); "physical, gait calibrated" on request)

The tables of sessions 1-4 (run, --prior-maps) are the ideal world (physics.Physics.ideal()): the report's
experiment; --worlds puts the physical world beside it. The issue's figures are medians over seeds 0-9. A median of ten maxima moves by about a centimetre between two
equally good filters, so a change to the filter is judged on held-out seeds first (`--first-seed 50 --seeds 100`).
The runs are Dask tasks (isas_crawler.sweep): on a running scheduler with --scheduler, else on a local cluster of
--jobs workers (default: this machine's cores; --jobs 1 runs them in this process). Every run is seeded and gets
the scene, route and calibration as data, so the table is the same whichever way it ran.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from .experiment import PRIOR_MAPS, run_experiment
from .sensor_model import SensorModel

COLUMNS = ("final_error_m", "max_error_m", "mean_error_m", "best_particle_final_error_m", "best_particle_max_error_m",
           "path_max_error_m", "map_accuracy", "map_wall_recall")


def configurations(particles=(1, 1000), heading_deg=10.0):
    """(particles, likelihood, unknown heading rad); one particle has no weights, so no likelihood to compare."""
    out = []
    for h in (None, math.radians(heading_deg)):
        for n in particles:
            for lk in (("sonar",) if n == 1 else ("sonar", "heuristic")):
                out.append((n, lk, h))
    return out


def world():
    """(scene, route, calibration) of the experiment, read here and handed to every run as data (a Dask worker
    needs no scene files)."""
    from .. import sim
    from ..calibration import default_calibration
    return (sim.load_scene(sim.default_scene_path()), sim.load_route(sim.SCENES_DIR / "table.route.json"),
            default_calibration())


def _metrics(task):
    from ..physics import Physics
    (scene, route, cal), n, s, lk, h, model, gyro = task
    return run_experiment(scene, route, particles=n, seed=s, likelihood=lk, unknown_heading=h, calibration=cal,
                          model=model, gyro=gyro, physics=Physics.ideal()).metrics


def sensor_model(settings=()) -> SensorModel:
    """SensorModel with fields changed by "name=value" strings (--model), for sweeps that others can repeat."""
    fields = {f.name for f in dataclasses.fields(SensorModel)}
    changes = {}
    for item in settings:
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"--model wants name=value with a SensorModel field ({', '.join(sorted(fields))}), "
                             f"got {item!r}")
        try:
            changes[name] = float(value)
        except ValueError as e:
            raise ValueError(f"--model {name}: not a number: {value!r}") from e
    return dataclasses.replace(SensorModel(), **changes)


def _sweep(fn, tasks, jobs, scheduler, bar, progress):
    """The runs as Dask tasks (isas_crawler.sweep), with a tqdm bar on a terminal; says how they ran."""
    from ..progress import progress_bar
    from ..sweep import run_map
    with (bar if bar is not None else progress_bar(len(tasks), "accuracy", unit="run")) as b:
        results, ran = run_map(fn, tasks, scheduler=scheduler, workers=jobs, progress=b)
    progress(f"accuracy: {ran}")
    return results


def run(seeds=10, particles=(1, 1000), heading_deg=10.0, progress=None, first_seed=0, jobs=None, model=None,
        gyro=False, scheduler=None, bar=None):
    """One row per configuration: medians (and the worst) over seeds first_seed .. first_seed + seeds - 1. The runs
    are Dask tasks: on the scheduler at `scheduler`, else on a local cluster of `jobs` workers (default: the
    machine's cores; 1: in this process); the same figures either way (every run is seeded). model: a
    SensorModel; gyro: the filter also gets each motion's gyro-measured heading change (run_experiment)."""
    progress = progress or (lambda m: print(m, file=sys.stderr, flush=True))
    rows = []
    seed_list = range(first_seed, first_seed + seeds)
    configs = configurations(particles, heading_deg)
    w = world()
    results = _sweep(_metrics, [(w, n, s, lk, h, model, gyro) for n, lk, h in configs for s in seed_list], jobs,
                     scheduler, bar, progress)
    for i, (n, lk, h) in enumerate(configs):
        per_seed = results[i * seeds:(i + 1) * seeds]
        row = {"particles": n, "likelihood": (lk if n > 1 else "-") + (" + gyro" if gyro else ""),
               "gyro": bool(gyro), "start_heading": "known" if h is None
               else f"+-{heading_deg:g} deg", "seeds": seeds, "first_seed": first_seed,
               "steps": per_seed[0]["steps"]}
        for c in COLUMNS:
            vals = np.array([m[c] for m in per_seed])
            row[c] = float(np.median(vals))
            row[c + "_worst"] = float(vals.min() if c.startswith("map") else vals.max())
        rows.append(row)
        progress(f"accuracy: {n} particles, {row['likelihood']}, heading {row['start_heading']}: final "
                 f"{row['final_error_m'] * 100:.1f} cm, max {row['max_error_m'] * 100:.1f} cm "
                 f"({float(np.median([m['seconds'] for m in per_seed])):.1f} s per run)")
    return rows


def _prior_metrics(task):
    from ..physics import Physics
    (scene, route, cal), n, s, prior, model = task
    return run_experiment(scene, route, particles=n, seed=s, calibration=cal, prior_map=prior, model=model,
                          physics=Physics.ideal()).metrics
# ---- ideal world against the physical one (docs/slam.md, "Physical world") ---------------------------------

# scenes/NAME.json walked along scenes/NAME.route.json; alcove is held out: no setting was ever tuned on it
WORLD_SCENES = ("table", "slanted", "gap", "alcove")
WORLDS = ("ideal", "ideal, gyro", "ideal, gyro calibrated", "physical", "physical, gyro", "physical, gyro calibrated",
          "physical, gait calibrated")
DEFAULT_WORLDS = WORLDS[:6]  # the docs' table; "gait calibrated": --world-kinds
CALIBRATION_SEED = 1000  # the calibration's own walk: never one of the table's seeds
WORLD_COLUMNS = ("final_error_m", "max_error_m", "mean_error_m", "best_particle_final_error_m", "best_particle_max_error_m",
                 "final_heading_error_deg", "max_heading_error_deg",
                 "published_map_strict_accuracy", "published_map_cells_known", "published_map_wall_recall",
                 "published_map_free_outside", "map_strict_accuracy", "map_cells_known", "map_accuracy",
                 "map_wall_recall", "map_free_outside")


def _scene_and_route(name):
    from ..sim import SCENES_DIR, load_route, load_scene
    return load_scene(SCENES_DIR / f"{name}.json"), load_route(SCENES_DIR / f"{name}.route.json")


_CALIBRATED = {}


def world_calibration(scene_name, physics):
    """The filter's calibration in the physical world: `crawler calibrate gait` walked in the scene
    (calibrate.calibrate_gait_in_world, seed CALIBRATION_SEED), so the surface's systematic error is measured."""
    from ..calibrate import calibrate_gait_in_world
    key = (scene_name, physics)
    if key not in _CALIBRATED:
        scene, _ = _scene_and_route(scene_name)
        _CALIBRATED[key] = calibrate_gait_in_world(scene, physics, seed=CALIBRATION_SEED)
    return _CALIBRATED[key]


def _world_metrics(args):
    from ..physics import Physics, physics_from_options
    scene_name, world, seed, particles, model, off = args
    scene, route = _scene_and_route(scene_name)
    physics = Physics.ideal() if world.startswith("ideal") else physics_from_options(off=off)
    fcal = world_calibration(scene_name, physics) if world.endswith("gait calibrated") else None
    return run_experiment(scene, route, particles, seed, physics=physics, filter_calibration=fcal,
                          model=model, gyro=world.endswith(("gyro", "gyro calibrated")),
                          calibrate_gyro=world.endswith("gyro calibrated")).metrics


def run_worlds(seeds=10, first_seed=0, scenes=WORLD_SCENES, worlds=DEFAULT_WORLDS, particles=1000, jobs=None,
               model=None, physics_off="", progress=None):
    """One row per scene and world (WORLDS): medians (and the worst) over the seeds of the experiment in the ideal
    world and in the physical one, each without and with the gyro (the filter gets every movement's turn as the
    IMU summed it, less the offset read at rest: run_experiment's gyro), with the gyro calibrated first (`crawler
    calibrate gyro` with the seed's robot: run_experiment's calibrate_gyro), or in the physical world with the gait
    calibrated there."""
    bad = [w for w in worlds if w not in WORLDS]
    if bad:
        raise ValueError(f"unknown world(s) {', '.join(bad)}; known: {'; '.join(WORLDS)}")
    progress = progress or (lambda m: print(m, file=sys.stderr, flush=True))
    rows = []
    for sc in scenes:
        for w in worlds:
            t0 = time.perf_counter()
            per_seed = _sweep(_world_metrics, [(sc, w, s, particles, model, physics_off)
                                               for s in range(first_seed, first_seed + seeds)], jobs, None, None,
                              progress)
            row = {"scene": sc, "world": w + (f" without {physics_off}" if physics_off and not w.startswith("ideal")
                                              else ""),
                   "particles": particles, "seeds": seeds, "first_seed": first_seed,
                   "steps": per_seed[0]["steps"]}
            for c in WORLD_COLUMNS:
                vals = np.array([m[c] for m in per_seed], dtype=float)
                row[c] = float(np.median(vals))
                row[c + "_worst"] = float(vals.min() if "map_" in c and not c.endswith(("_free_outside", "_known"))
                                          else vals.max())
            rows.append(row)
            progress(f"accuracy: {sc}, {row['world']}: final {row['final_error_m'] * 100:.1f} cm, max "
                     f"{row['max_error_m'] * 100:.1f} cm, strict map published "
                     f"{row['published_map_strict_accuracy'] * 100:.1f} % (particle's {row['map_strict_accuracy'] * 100:.1f} %) "
                     f"({time.perf_counter() - t0:.0f} s)")
    return rows


def world_table(rows) -> str:
    """The --worlds table: position, heading, then the published map (publish.rebuild_map: the goal's strict map
    quality) and the best particle's own map beside it, each with the cells it knows."""
    lines = ["| scene | world | final error (cm) | max error (cm) | mean error (cm) | best particle: final / max (cm) "
             "| heading error: final / max (°) | "
             "published map: strict quality / cells known / walls found / free cells outside | "
             "best particle's map: strict quality / cells known / walls found / free cells outside |",
             "|" + "---|" * 9]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['world']} | {r['final_error_m'] * 100:.1f} | {r['max_error_m'] * 100:.1f} | "
                     f"{r['mean_error_m'] * 100:.1f} | {r['best_particle_final_error_m'] * 100:.1f} / "
                     f"{r['best_particle_max_error_m'] * 100:.1f} | {r['final_heading_error_deg']:.1f} / "
                     f"{r['max_heading_error_deg']:.1f} | {r['published_map_strict_accuracy'] * 100:.1f} % / "
                     f"{r['published_map_cells_known']:.0f} / {r['published_map_wall_recall'] * 100:.0f} % / "
                     f"{r['published_map_free_outside']:.0f} | {r['map_strict_accuracy'] * 100:.1f} % / "
                     f"{r['map_cells_known']:.0f} / {r['map_wall_recall'] * 100:.0f} % / {r['map_free_outside']:.0f} |")
    return "\n".join(lines)


def run_prior_maps(seeds=10, particles=1000, progress=None, model=None, jobs=None, first_seed=0, scheduler=None,
                   bar=None):
    """The experiment with the scene given to the filter beforehand (experiment.set_prior_map): how far the error
    comes from building the map rather than from locating the crawler in it. Rows: no prior, then PRIOR_MAPS.
    jobs, scheduler: where the runs run, as in run()."""
    progress = progress or (lambda m: print(m, file=sys.stderr, flush=True))
    rows = []
    priors = (None,) + PRIOR_MAPS
    w = world()
    seed_list = range(first_seed, first_seed + seeds)
    results = _sweep(_prior_metrics, [(w, particles, s, prior, model) for prior in priors for s in seed_list],
                     jobs, scheduler, bar, progress)
    for i, prior in enumerate(priors):
        per_seed = results[i * seeds:(i + 1) * seeds]
        row = {"prior_map": prior or "none (the real run)", "particles": particles, "seeds": seeds,
               "first_seed": first_seed}
        for c in ("final_error_m", "max_error_m", "mean_error_m", "best_particle_max_error_m",
                  "nearest_particle_max_error_m", "half_weight_max_error_m", "truth_beyond_belief_share"):
            row[c] = float(np.median([m[c] for m in per_seed]))
        rows.append(row)
        progress(f"accuracy: prior map {row['prior_map']}: max {row['max_error_m'] * 100:.1f} cm")
    return rows


def prior_table(rows) -> str:
    lines = ["| map given beforehand | final error (cm) | max error (cm) | mean error (cm) | max error, best "
             "particle (cm) | max error of the nearest particle (cm) | max error within which half the weight lies (cm) | "
             "steps with the truth beyond 90 % of the weight |",
             "|" + "---|" * 8]
    for r in rows:
        lines.append(f"| {r['prior_map']} | {r['final_error_m'] * 100:.1f} | {r['max_error_m'] * 100:.1f} | "
                     f"{r['mean_error_m'] * 100:.1f} | {r['best_particle_max_error_m'] * 100:.1f} | "
                     f"{r['nearest_particle_max_error_m'] * 100:.1f} | {r['half_weight_max_error_m'] * 100:.1f} | "
                     f"{r['truth_beyond_belief_share'] * 100:.0f} % |")
    return "\n".join(lines)


def table(rows) -> str:
    head = ("| particles | likelihood | start heading | final error (cm) | max error (cm) | mean error (cm) | "
            "best particle: final / max (cm) | max error of the final path (cm) | map cells right | walls found |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        lines.append(f"| {r['particles']} | {r['likelihood']} | {r['start_heading']} | "
                     f"{r['final_error_m'] * 100:.1f} | {r['max_error_m'] * 100:.1f} | {r['mean_error_m'] * 100:.1f} | "
                     f"{r['best_particle_final_error_m'] * 100:.1f} / {r['best_particle_max_error_m'] * 100:.1f} | "
                     f"{r['path_max_error_m'] * 100:.1f} | {r['map_accuracy'] * 100:.1f} % | "
                     f"{r['map_wall_recall'] * 100:.0f} % |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isas_crawler.slam.accuracy", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="how many seeds (default 10)")
    ap.add_argument("--first-seed", type=int, default=0, help="the first seed (default 0: the issue's seeds 0-9)")
    ap.add_argument("--jobs", type=int, metavar="N",
                    help="local Dask workers, one numba thread each (default: this machine's cores; 1: in this "
                         "process)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="run the runs on a running Dask scheduler instead (e.g. tcp://host:8786)")
    ap.add_argument("--particles", default="1,1000", help="particle counts (default 1,1000)")
    ap.add_argument("--heading-deg", type=float, default=10.0, help="unknown start heading, +- degrees")
    ap.add_argument("--model", action="append", default=[], metavar="FIELD=VALUE",
                    help="change a SensorModel field, e.g. --model cell_var=0.25 (repeatable)")
    ap.add_argument("--gyro", action="store_true",
                    help="the filter also gets each motion's heading change from a simulated z gyro (not the report's)")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    ap.add_argument("--prior-maps", action="store_true",
                    help="instead: 1,000 particles given the scene's map beforehand (truth, walls, free) against none")
    ap.add_argument("--worlds", action="store_true",
                    help="instead: ideal against physical world (and with the gait calibrated there), 1,000 "
                         "particles, over the scenes of --scenes")
    ap.add_argument("--scenes", default=",".join(WORLD_SCENES), help="--worlds: scene names (scenes/NAME.json)")
    ap.add_argument("--physics-off", default="", metavar="EFFECT[,EFFECT]",
                    help="--worlds: physical effects switched off (physics.EFFECTS)")
    ap.add_argument("--world-kinds", default=";".join(DEFAULT_WORLDS), metavar="KIND[;KIND]",
                    help=f"--worlds: the rows of each scene, ';'-separated, from: {'; '.join(WORLDS)}")
    a = ap.parse_args(argv)
    try:
        counts = tuple(int(v) for v in a.particles.split(","))
    except ValueError:
        ap.error(f"--particles: expected counts like 1,1000, got {a.particles!r}")
    try:
        model = sensor_model(a.model)
    except ValueError as e:
        ap.error(str(e))
    if a.seeds < 1 or min(counts) < 1 or (a.jobs is not None and a.jobs < 1) or a.first_seed < 0:
        ap.error("--seeds, --jobs and particle counts must be >= 1, --first-seed >= 0")
    from ..sweep import SweepError
    try:
        if a.worlds:
            rows = run_worlds(a.seeds, a.first_seed, tuple(a.scenes.split(",")), particles=max(counts),
                              jobs=a.jobs, model=model, physics_off=a.physics_off,
                              worlds=tuple(w.strip() for w in a.world_kinds.split(";") if w.strip()))
            print(world_table(rows))
        elif a.prior_maps:
            rows = run_prior_maps(a.seeds, model=model, jobs=a.jobs, first_seed=a.first_seed, scheduler=a.scheduler)
            print(prior_table(rows))
        else:
            rows = run(a.seeds, counts, a.heading_deg, first_seed=a.first_seed, jobs=a.jobs, model=model,
                       gyro=a.gyro, scheduler=a.scheduler)
            print(table(rows))
    except SweepError as e:
        print(f"accuracy: {e}", file=sys.stderr)
        return 2
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
