"""`crawler sim | replay | demo` (docs/demo.md); `register(subparsers)` adds them."""
from __future__ import annotations

import argparse

import json
import sys
from pathlib import Path

PROFILE_HELP = "forward, backward, turn_left, turn_right, step_left, step_right"


def register(subparsers):
    from ..cli import add_physics_options
    p = subparsers.add_parser(
        "sim", help="headless simulation + FastSLAM: PNGs and metrics.json",
        description="SimCrawler in a scene walking a route, FastSLAM live after every step. Writes map.png, "
                    "routes.png, error.png, metrics.json and the run log to --out. With --seeds K: the median "
                    "table over K seeds (1 particle, N with the sonar and the heuristic likelihood, start "
                    "heading known and unknown).")
    p.add_argument("--scene", metavar="FILE", help="scene JSON (default scenes/table.json)")
    p.add_argument("--particles", type=int, default=1000, metavar="N", help="particles (default 1000)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, metavar="K",
                   help="walk an automatic route of K motions that keeps clear of the walls and revisits places")
    g.add_argument("--route", metavar="FILE",
                   help=f"route JSON ({{\"motions\": [...]}} of {PROFILE_HELP}); default: SCENE.route.json "
                        "next to the scene if it exists, else --steps 100")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the world and the filter (default 0)")
    p.add_argument("--seeds", type=int, metavar="K", help="run K seeds (S, S+1, …) per configuration and print "
                                                          "the median table (written to --out/seeds.json)")
    add_sweep_arguments(p)
    p.add_argument("--likelihood", choices=("sonar", "heuristic"), default="sonar",
                   help="particle weights: the sonar range likelihood or the report's 1/(1+MSE) heuristic")
    p.add_argument("--unknown-heading", type=float, metavar="DEG",
                   help="the true start heading is off by up to ±DEG (seeded) and the filter starts uncertain")
    p.add_argument("--gyro", action=argparse.BooleanOptionalAction, default=None,
                   help="each step's prediction also gets the IMU's summed z rate over the MOVE, less the offset "
                        "read at rest (docs/slam.md; default on, as in crawler demo: the robot has the IMU; "
                        "--no-gyro: the sonar and the gait alone, the report's experiment)")
    p.add_argument("--calibrate-gyro", action="store_true",
                   help="first `crawler calibrate gyro` with the simulated robot of --seed (whole turns in place, "
                        "read by a simulated operator), and predict with the gyro scale it fitted")
    p.add_argument("--out", metavar="DIR", default="out/sim", help="output directory (default out/sim)")
    add_physics_options(p)
    p.set_defaults(func=main_sim)

    p = subparsers.add_parser(
        "replay", help="FastSLAM offline over a recorded run log",
        description="Runs FastSLAM over a run log (from crawler sim, demo, gui or any SDK run) and writes the "
                    "same outputs as crawler sim. The true route is drawn when the log has one.")
    p.add_argument("log", metavar="LOG", help="run log (JSON Lines)")
    p.add_argument("--particles", type=int, default=1000, metavar="N", help="particles (default 1000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the filter (default 0)")
    p.add_argument("--likelihood", choices=("sonar", "heuristic"), default="sonar")
    p.add_argument("--gyro", action=argparse.BooleanOptionalAction, default=None,
                   help="predict with the IMU turns the log holds (default: as the logged run did)")
    p.add_argument("--out", metavar="DIR", default="out/replay", help="output directory (default out/replay)")
    p.set_defaults(func=main_replay)

    p = subparsers.add_parser(
        "demo", help="the main job: twin + default route over REST + live FastSLAM → out/demo/",
        description="Starts the digital twin (the firmware ELF in simavr) in the default scene, walks the default "
                    "route through REST with the SDK, runs FastSLAM live and writes out/demo/ (map.png, "
                    "routes.png, error.png, metrics.json, run.jsonl). `make demo` builds what it needs first.")
    p.add_argument("--out", metavar="DIR", default="out/demo", help="output directory (default out/demo)")
    p.add_argument("--scene", metavar="FILE", help="scene JSON (default scenes/table.json)")
    p.add_argument("--route", metavar="FILE", help="route JSON (default SCENE.route.json)")
    p.add_argument("--steps", type=int, metavar="K", help="walk only the first K motions of the route")
    p.add_argument("--particles", type=int, default=1000, metavar="N", help="particles (default 1000)")
    p.add_argument("--speed", type=float, default=None, metavar="X",
                   help="twin speed, simulated/wall time (default 4)")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.add_argument("--firmware", metavar="ELF", help="firmware ELF (default .pio/build/yun_debian/firmware.elf)")
    p.add_argument("--rig", metavar="BIN", help="hil rig binary (default build/hil/crawler-rig)")
    p.add_argument("--gyro", action=argparse.BooleanOptionalAction, default=None,
                   help="FastSLAM also predicts with the IMU's turn after each MOVE, the firmware's sum of the "
                        "twin's gyro less the offset read at rest (default on, as the robot has the IMU; "
                        "--no-gyro: the sonar and the gait alone, the report's experiment)")
    p.add_argument("--calibrate-gyro", action="store_true",
                   help="first `crawler calibrate gyro` in the twin (whole turns in place at the start, read off "
                        "the twin's world by a simulated operator), then the route from the start again")
    add_physics_options(p, "the twin's")
    p.set_defaults(func=main_demo)


def add_sweep_arguments(p, what="--seeds") -> None:
    """--scheduler and --jobs of a sweep (isas_crawler.sweep), for every command that runs one."""
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help=f"with {what}: run the runs as tasks on a running Dask scheduler (e.g. tcp://host:8786; "
                        "its workers need only isas-crawler installed)")
    p.add_argument("--jobs", type=int, metavar="N",
                   help=f"with {what} and no --scheduler: a local Dask cluster of N worker processes (default: "
                        "this machine's cores; 1 runs them in this process)")


def fail(cmd, msg) -> int:
    """One line on stderr, exit code 2 (bad usage or input)."""
    print(f"crawler {cmd}: {msg}", file=sys.stderr)
    return 2


def _route_for(args, scene, scene_path):
    from ..control.route import Pilot, RouteError
    from ..sim import SceneError, load_route
    if args.steps is not None:
        if args.steps < 1:
            raise RouteError(f"--steps must be >= 1, got {args.steps}")
        Pilot(scene)  # fails now, with a clear message, when the scene leaves no room to move
        return args.steps, f"automatic route of {args.steps} motions (steered clear of the walls)"
    route = Path(args.route) if args.route else scene_path.with_name(scene_path.stem + ".route.json")
    if args.route or route.is_file():
        try:
            return load_route(route), str(route)
        except SceneError as e:
            raise RouteError(str(e)) from e
    Pilot(scene)
    return 100, "automatic route of 100 motions (steered clear of the walls)"


def main_sim(args) -> int:
    from ..control.route import RouteError
    from ..progress import progress_bar
    from ..sim import SceneError, default_scene_path, load_scene
    from ..sweep import SweepError
    from .headless import format_table, seed_table, simulate
    if args.particles < 1:
        return fail("sim", f"--particles must be >= 1, got {args.particles}")
    if args.seeds is not None and args.seeds < 1:
        return fail("sim", f"--seeds must be >= 1, got {args.seeds}")
    if args.jobs is not None and args.jobs < 1:
        return fail("sim", f"--jobs must be >= 1, got {args.jobs}")
    scene_path = Path(args.scene) if args.scene else default_scene_path()
    try:
        scene = load_scene(scene_path)
        names, route_desc = _route_for(args, scene, scene_path)
    except (SceneError, RouteError) as e:
        return fail("sim", e)
    from ..physics import physics_from_options
    try:
        physics = physics_from_options(args.ideal, args.physics_off)
    except ValueError as e:
        return fail("sim", e)
    from .headless import DEFAULT_GYRO
    if args.gyro is None:
        args.gyro = DEFAULT_GYRO
    out = Path(args.out)
    print(f"sim: scene {scene_path}, {route_desc}, {args.particles} particles, likelihood {args.likelihood}, "
          f"{physics.describe()} world" + (", gyro" if args.gyro else ", no gyro"), file=sys.stderr)
    if args.seeds:
        with progress_bar(5 * args.seeds, "sim seeds", unit="run") as bar:
            try:
                rows, ran = seed_table(scene, names, args.particles, args.seeds, args.seed, progress=bar,
                                       gyro=args.gyro, scheduler=args.scheduler, workers=args.jobs,
                                       physics=physics)
            except SweepError as e:
                return fail("sim", e)
        out.mkdir(parents=True, exist_ok=True)
        (out / "seeds.json").write_text(json.dumps({"scene": str(scene_path), "route": route_desc,
                                                    "steps": names if isinstance(names, int) else len(names),
                                                    "rows": rows, "ran": ran.to_dict()}, indent=1) + "\n")
        print(format_table(rows, names if isinstance(names, int) else len(names)))
        print(f"sim seeds: {ran}", file=sys.stderr)
        print(f"written: {out / 'seeds.json'}", file=sys.stderr)
        return 0
    with progress_bar(names if isinstance(names, int) else len(names), "sim") as bar:
        _, m = simulate(scene, names, args.particles, args.seed, args.likelihood, args.unknown_heading, out=out,
                        progress=bar, title=scene.name, gyro=args.gyro, physics=physics,
                        calibrate_gyro=args.calibrate_gyro)
    print(_summary_line("sim", m))
    print(f"written: {', '.join(m['files'].values())}", file=sys.stderr)
    return 0


def _summary_line(what, m) -> str:
    def cm(v):
        return "n/a" if v is None else f"{100 * v:.1f} cm"
    return (f"{what}: {m['steps']} steps, {m['particles']} particles, error final {cm(m['final_error_m'])}, "
            f"max {cm(m['max_error_m'])}, mean {cm(m['mean_error_m'])}, seed {m['seed']}")


def main_replay(args) -> int:
    from ..progress import progress_bar
    from ..runlog import RunLogError
    from ..sim import SceneError
    from .headless import ReplayError, replay
    if args.particles < 1:
        return fail("replay", f"--particles must be >= 1, got {args.particles}")
    if not Path(args.log).is_file():
        return fail("replay", f"no run log at {args.log}")
    try:
        with progress_bar(1, "replay") as bar:
            _, m = replay(args.log, args.particles, args.seed, Path(args.out), args.likelihood, progress=bar,
                          gyro=args.gyro)
    except (RunLogError, ReplayError, SceneError) as e:
        return fail("replay", e)
    print(_summary_line("replay", m))
    if m["final_error_m"] is None:
        print("replay: the log has no true poses (a real robot): no error figures", file=sys.stderr)
    print(f"written: {', '.join(m['files'].values())}", file=sys.stderr)
    return 0


def main_demo(args) -> int:
    from .demo import DEFAULT_SPEED, main_demo as run
    if args.speed is None:
        args.speed = DEFAULT_SPEED
    if args.particles < 1:
        return fail("demo", f"--particles must be >= 1, got {args.particles}")
    return run(args)
