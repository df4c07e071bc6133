"""`crawler map convert | info` and `crawler log convert | info | show`: ROS maps, scenes and MCAP run logs."""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

MAP_KINDS = {".yaml": "ROS map_server map (YAML + image)", ".yml": "ROS map_server map (YAML + image)",
             ".json": "scene (walls as polylines)"}


def register(subparsers):
    p = subparsers.add_parser(
        "map", help="ROS map_server maps: convert to and from scenes, show what one holds",
        description="Maps in ROS map_server's format (map.yaml + map.pgm, as every run directory holds) and "
                    "simulation scenes. See docs/formats.md.")
    sub = p.add_subparsers(dest="map_command", metavar="convert|info", required=True)
    c = sub.add_parser("convert", help="a ROS map to a scene or a scene to a ROS map (by the file names)",
                       description="SRC and DST by their suffix: .yaml (ROS map_server map; its .pgm is written "
                                   "beside it) or .json (a scene). map → scene: walls along the outline of the "
                                   "occupied cells; scene → map: its walls rasterised, the rest free.")
    c.add_argument("src", metavar="SRC", help="map.yaml or scene.json")
    c.add_argument("dst", metavar="DST", help="scene.json or map.yaml")
    c.add_argument("--resolution", type=float, default=0.02, metavar="M",
                   help="scene → map: metres per cell (default 0.02, the SLAM's)")
    c.add_argument("--start", metavar="X,Y,THETA",
                   help="map → scene: the crawler's start pose (default: the free cell with the most room)")
    c.add_argument("--name", help="map → scene: the scene's name (default: DST's stem)")
    c.set_defaults(func=main_map_convert)
    i = sub.add_parser("info", help="what a ROS map holds: size, resolution, origin, cells")
    i.add_argument("map", metavar="MAP.yaml")
    i.set_defaults(func=main_map_info)

    p = subparsers.add_parser(
        "log", help="run logs as MCAP for Foxglove: convert a run.jsonl, show what a run.mcap holds",
        description="Every run directory holds run.mcap beside run.jsonl; `log convert` makes one of an older "
                    "run log by replaying its SLAM. See docs/formats.md.")
    sub = p.add_subparsers(dest="log_command", metavar="convert|info|show", required=True)
    c = sub.add_parser("convert", help="run.jsonl → run.mcap (replays the log's SLAM for the map and particles)",
                       description="Writes the run log's commands, replies, scans and motions and, from a replay "
                                   "of its SLAM with the filter its start record names (or the options), the map, "
                                   "particles and routes of every step.")
    c.add_argument("log", metavar="RUN.jsonl")
    c.add_argument("mcap", metavar="RUN.mcap")
    c.add_argument("--particles", type=int, metavar="N", help="particles (default: the log's, else 1000)")
    c.add_argument("--seed", type=int, metavar="S", help="filter seed (default: the log's, else 0)")
    c.add_argument("--likelihood", choices=("sonar", "heuristic"), help="default: the log's, else sonar")
    c.add_argument("--gyro", action=argparse.BooleanOptionalAction, default=None,
                   help="predict with the IMU turns the log holds (default: as the log was recorded; --no-gyro: "
                        "without them)")
    c.set_defaults(func=main_log_convert)
    i = sub.add_parser("info", help="topics, schemas, message counts and time span of an MCAP file")
    i.add_argument("mcap", metavar="RUN.mcap")
    i.set_defaults(func=main_log_info)
    s = sub.add_parser("show", help="draw what a run.mcap holds at a step: map, routes, particles (a PNG)")
    s.add_argument("mcap", metavar="RUN.mcap")
    s.add_argument("--out", metavar="PNG", help="picture to write (default: RUN.png beside the file)")
    s.add_argument("--step", type=int, metavar="K", help="the step to draw (default: the last)")
    s.set_defaults(func=main_log_show)


def _fail(cmd, msg) -> int:
    print(f"crawler {cmd}: {msg}", file=sys.stderr)
    return 2


def _start(text):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"--start wants X,Y,THETA (metres, radians), got {text!r}")
    return tuple(vals)


def main_map_convert(args) -> int:
    from ..sim import SceneError, load_scene, save_scene
    from .rosmap import MapError, map_from_scene, read_map, scene_from_map, write_map
    src, dst = Path(args.src), Path(args.dst)
    kinds = (src.suffix.lower(), dst.suffix.lower())
    for p, k in zip((src, dst), kinds):
        if k not in MAP_KINDS:
            return _fail("map convert", f"{p}: a map is .yaml (ROS map_server) or .json (scene), not {k or 'no suffix'}")
    if (kinds[0] == ".json") == (kinds[1] == ".json"):
        return _fail("map convert", "one side is a ROS map (.yaml), the other a scene (.json)")
    if not src.is_file():
        return _fail("map convert", f"no such file: {src}")
    try:
        if kinds[0] == ".json":
            if not (math.isfinite(args.resolution) and args.resolution > 0):
                return _fail("map convert", f"--resolution must be > 0, got {args.resolution}")
            m = map_from_scene(load_scene(src), args.resolution)
            y, pgm = write_map(m, dst)
            print(f"map convert: scene {src} → {y} + {pgm.name} ({m.shape[1]} x {m.shape[0]} cells at "
                  f"{m.resolution:g} m, {int((m.occupancy == 100).sum())} occupied)")
        else:
            start = _start(args.start) if args.start else None
            m = read_map(src)
            scene = scene_from_map(m, args.name or dst.stem, start=start)
            dst.parent.mkdir(parents=True, exist_ok=True)
            save_scene(scene, dst)
            print(f"map convert: map {src} → scene {dst} ({len(scene.walls)} walls, start "
                  f"{', '.join(f'{v:.3f}' for v in scene.start)})")
    except (MapError, SceneError, ValueError, OSError) as e:
        return _fail("map convert", e)
    return 0


def main_map_info(args) -> int:
    from .rosmap import MapError, read_map
    try:
        m = read_map(args.map)
    except MapError as e:
        return _fail("map info", e)
    occ = m.occupancy
    print(json.dumps({"cells": [int(occ.shape[1]), int(occ.shape[0])], "resolution": m.resolution,
                      "origin": list(m.origin), "mode": m.mode, "negate": m.negate,
                      "occupied_thresh": m.occupied_thresh, "free_thresh": m.free_thresh,
                      "occupied": int((occ > 50).sum()), "free": int(((occ >= 0) & (occ < 50)).sum()),
                      "unknown": int((occ < 0).sum())}, indent=1))
    return 0


def main_log_convert(args) -> int:
    from ..progress import progress_bar
    from ..runlog import RunLogError
    from ..sim import SceneError
    from ..runs.headless import ReplayError, log_to_mcap
    if not Path(args.log).is_file():
        return _fail("log convert", f"no run log at {args.log}")
    if args.particles is not None and args.particles < 1:
        return _fail("log convert", f"--particles must be >= 1, got {args.particles}")
    try:
        with progress_bar(1, "log convert") as bar:
            done = log_to_mcap(args.log, args.mcap, progress=bar, particles=args.particles, seed=args.seed,
                               likelihood=args.likelihood, gyro=args.gyro)
    except (RunLogError, ReplayError, SceneError) as e:
        return _fail("log convert", e)
    s = done["settings"]
    print(f"log convert: {args.log} → {done['mcap']}: {done['steps']} steps, SLAM replayed with {s['particles']} "
          f"particles, seed {s['seed']}, {s['likelihood']}" + (", gyro" if s["gyro"] else ""))
    strayed = done["estimate_strayed_m"]
    if strayed is None:
        print("log convert: the log records no estimates to compare the replay with", file=sys.stderr)
    elif strayed > 1e-9:
        print(f"log convert: the replayed estimate differs from the logged one by up to {100 * strayed:.1f} cm "
              "(another filter than the run's: give --particles/--seed/--likelihood as it ran)", file=sys.stderr)
    return 0


def main_log_info(args) -> int:
    from .mcaplog import summary
    try:
        s = summary(args.mcap)
    except (OSError, ValueError) as e:
        return _fail("log info", e)
    except Exception as e:  # the mcap reader's own errors on a file that is not MCAP
        return _fail("log info", f"{args.mcap}: not a readable MCAP file ({type(e).__name__}: {e})")
    span = (s["end_ns"] - s["start_ns"]) / 1e9 if s["start_ns"] is not None else 0.0
    print(f"{args.mcap}: {sum(c for _, c in s['topics'].values())} messages over {span:.1f} s")
    for topic, (schema, count) in sorted(s["topics"].items()):
        print(f"  {topic:<16} {schema:<24} {count:>6}")
    for name, meta in s["metadata"].items():
        print(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    return 0


def main_log_show(args) -> int:
    from .mcaplog import read_mcap, show_step
    try:
        msgs = read_mcap(args.mcap)
        out = Path(args.out) if args.out else Path(args.mcap).with_suffix(".png")
        step = show_step(msgs, out, args.step)
    except (OSError, ValueError, KeyError, IndexError) as e:
        return _fail("log show", e)
    print(f"log show: step {step} of {args.mcap} → {out}")
    return 0
