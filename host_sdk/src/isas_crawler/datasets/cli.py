"""`crawler dataset run LOG [LOG ...] [--relations REL ...] [--particles N] [--seed S] [--seeds K] [--scheduler ADDRESS]
[--jobs N] [--out DIR] [--json]`: registered into the crawler CLI by isas_crawler.cli.

One log and one seed: the map, the trajectory and the metric of that run in --out. Several logs or --seeds K: a
sweep (datasets.sweep.run_many on Dask, isas_crawler.sweep): one row per (log, seed), the median per log, written
to --out/seeds.json."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _positive(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError("must be >= 1")
    return v


def register(subparsers):
    from ..runs.cli import add_sweep_arguments

    p = subparsers.add_parser("dataset", help="run the SLAM over a recorded laser data set (CARMEN logs)")
    which = p.add_subparsers(dest="dataset", metavar="WHAT")
    r = which.add_parser("run", help="FastSLAM over a CARMEN log: map (PNG, ROS map.yaml + map.pgm), trajectory "
                                     "and, with --relations, Kümmerle's metric")
    r.add_argument("logs", nargs="+", metavar="LOG", help="CARMEN log (.clf, .log; gzip read as such); several logs "
                                                          "run as a sweep")
    r.add_argument("--relations", metavar="REL", action="append",
                   help="relations file (t1 t2 x y z roll pitch yaw per line); with several logs give it once per "
                        "log, in their order")
    r.add_argument("--particles", type=_positive, default=30, metavar="N", help="particles (default 30)")
    r.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    r.add_argument("--seeds", type=_positive, metavar="K",
                   help="run K seeds (S, S+1, ...) of every log as a sweep and print the table (written to "
                        "--out/seeds.json)")
    add_sweep_arguments(r, what="--seeds or several logs")
    r.add_argument("--out", metavar="DIR", help="output folder (default out/dataset/<log name>)")
    r.add_argument("--min-travel", type=float, default=None, metavar="M",
                   help="use a scan after the robot moved this far (default 0.2 m)")
    r.add_argument("--min-turn", type=float, default=None, metavar="RAD",
                   help="or turned this much (default 0.25 rad)")
    r.add_argument("--json", action="store_true", help="print one JSON line of figures")
    r.set_defaults(func=_run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _run(args) -> int:
    from dataclasses import replace

    from ..progress import progress_bar
    from .carmen import CarmenError, read_carmen, with_odometry
    from .relations import RelationError, read_relations
    from .run import LaserFilter, run_log, select_scans

    cfg = LaserFilter()
    if args.jobs is not None and args.jobs < 1:
        return _fail(f"--jobs must be >= 1, got {args.jobs}")
    if args.relations and len(args.relations) != len(args.logs):
        return _fail(f"{len(args.logs)} logs but {len(args.relations)} --relations files (give one per log)")
    if args.min_travel is not None:
        cfg = replace(cfg, min_travel=args.min_travel)
    if args.min_turn is not None:
        cfg = replace(cfg, min_turn=args.min_turn)
    if len(args.logs) > 1 or args.seeds:
        return _sweep(args, cfg)
    log = args.logs[0]
    try:
        scans = with_odometry(read_carmen(log))
        rels = read_relations(args.relations[0]) if args.relations else None
    except (CarmenError, RelationError) as e:
        return _fail(e)
    except OSError as e:
        return _fail(f"{e.filename or log}: {e.strerror}")
    if not scans:
        return _fail(f"{log}: no laser scans with odometry")
    out = Path(args.out) if args.out else Path("out") / "dataset" / Path(log).name.split(".")[0]
    n_used = len(select_scans(scans, cfg.min_travel, cfg.min_turn))
    with progress_bar(n_used, f"dataset {Path(log).name}", unit="scan") as progress:
        result = run_log(log, particles=args.particles, seed=args.seed, relations=rels, cfg=cfg, out_dir=out,
                         progress=progress, scans=scans)
    s = result.summary()
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"dataset run: {s['scans_used']} scans, {args.particles} particles, {s['wall_s']:.1f} s for "
          f"{s['log_s']:.1f} s of log (realtime factor {s['realtime_factor']})")
    if result.score is not None:
        if result.score.matched:
            print(f"relations: {s['relations_matched']} of {result.score.total} matched within 0.1 s; "
                  f"translational error {s['trans_err_mean']:.3f} ± {s['trans_err_std']:.3f} m, rotational "
                  f"{s['rot_err_mean_deg']:.2f} ± {s['rot_err_std_deg']:.2f}°")
        else:
            print(f"relations: none of {result.score.total} matched a used scan within 0.1 s")
    for name, path in result.outputs.items():
        print(f"  {name}: {path}")
    return 0


def _fail(msg) -> int:
    print(f"crawler dataset run: {msg}", file=sys.stderr)
    return 2


def _sweep(args, cfg) -> int:
    """Every log with every seed as Dask tasks: the rows, the median per log, seeds.json."""
    import statistics

    from ..progress import progress_bar
    from ..sweep import SweepError
    from .carmen import CarmenError
    from .relations import RelationError
    from .sweep import run_many

    seeds = list(range(args.seed, args.seed + (args.seeds or 1)))
    out = Path(args.out) if args.out else Path("out") / "dataset" / "sweep"
    with progress_bar(len(args.logs) * len(seeds), "dataset sweep", unit="run") as bar:
        try:
            rows, ran = run_many(args.logs, seeds=seeds, particles=args.particles, relations=args.relations,
                                 cfg=cfg, scheduler=args.scheduler, workers=args.jobs, progress=bar)
        except (CarmenError, RelationError, SweepError, ValueError) as e:
            return _fail(e)
        except OSError as e:
            return _fail(f"{e.filename}: {e.strerror}")
    medians = []
    for log in dict.fromkeys(r["log"] for r in rows):
        mine = [r for r in rows if r["log"] == log]
        med = {"log": log, "seeds": len(mine)}
        for k in ("trans_err_mean", "rot_err_mean_deg", "realtime_factor"):
            vals = [r[k] for r in mine if r[k] is not None]
            med[k] = statistics.median(vals) if vals else None
        medians.append(med)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"particles": args.particles, "seeds": seeds, "rows": rows, "medians": medians, "ran": ran.to_dict()}
    (out / "seeds.json").write_text(json.dumps(doc, indent=1) + "\n")
    if args.json:
        print(json.dumps(doc))
        return 0

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)
    print(f"{'log':<28} {'seed':>5} {'scans':>6} {'trans m':>9} {'rot deg':>8} {'realtime':>9}")
    for r in rows:
        print(f"{Path(r['log']).name:<28} {r['seed']:>5} {r['scans_used']:>6} {num(r['trans_err_mean'], '.3f'):>9} "
              f"{num(r['rot_err_mean_deg'], '.2f'):>8} {num(r['realtime_factor'], '.2f'):>9}")
    for m in medians:
        print(f"{Path(m['log']).name:<28} {'median':>5} {'':>6} {num(m['trans_err_mean'], '.3f'):>9} "
              f"{num(m['rot_err_mean_deg'], '.2f'):>8} {num(m['realtime_factor'], '.2f'):>9}")
    print(f"dataset sweep: {ran}", file=sys.stderr)
    print(f"written: {out / 'seeds.json'}", file=sys.stderr)
    return 0
