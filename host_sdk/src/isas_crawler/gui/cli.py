"""`crawler gui` (docs/gui.md); `register(subparsers)` adds it."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..runs.cli import fail


def register(subparsers):
    p = subparsers.add_parser(
        "gui", help="the interactive GUI: scene editor, keyboard driving, live map",
        description="Scene editor (vertices of walls, Add Wall, Save/Load Map, Clear), Init Finish starts SLAM; "
                    "↑ forward ↓ backward ← turn left → turn right , step left . step right queue motions, "
                    "space executes them, Esc ends and shows the routes (written to --out). See docs/gui.md.")
    p.add_argument("--target", default="sim", metavar="sim|twin|URL",
                   help="sim (default), twin (the firmware in simavr), or a crawler URL (http://…, serial://…)")
    p.add_argument("--scene", metavar="FILE", help="scene to start editing from (default scenes/table.json; "
                                                   "'none' for an empty one)")
    p.add_argument("--particles", type=int, default=300, metavar="N", help="particles (default 300)")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.add_argument("--password", metavar="PW", help="REST password of a robot at a URL")
    p.add_argument("--speed", type=float, default=4.0, metavar="X",
                   help="twin speed, simulated/wall time (default 4; 1 = real time)")
    p.add_argument("--firmware", metavar="ELF", help="firmware ELF for --target twin")
    p.add_argument("--map-file", metavar="FILE", default="scene.json", help="file of Save Map / Load Map")
    p.add_argument("--out", metavar="DIR", default="out/gui", help="where Esc writes figures and the run log")
    p.add_argument("--replay", metavar="LOG", help="replay a run log in the window instead of driving a target "
                                                   "(Init Finish starts it)")
    p.add_argument("--script", metavar="TOKENS",
                   help="drive the window by tokens (see docs/gui.md), e.g. 'init up up left space esc'")
    p.add_argument("--gyro", action=argparse.BooleanOptionalAction, default=None,
                   help="FastSLAM also predicts with the IMU's turn after each MOVE (default on, as in crawler sim "
                        "and demo: the robot has the IMU; a --replay log: as its run did; --no-gyro: the sonar and "
                        "the gait alone)")
    p.set_defaults(func=main_gui)


def main_gui(args) -> int:
    from ..sim import SceneError, default_scene_path, load_scene
    from .window import ScriptError, parse_script, run_window
    if args.particles < 1:
        return fail("gui", f"--particles must be >= 1, got {args.particles}")
    target = args.target
    if target not in ("sim", "twin") and "://" not in target:
        return fail("gui", f"--target must be sim, twin or a URL (http://HOST[:PORT], serial://DEV), got {target!r}")
    from ..runlog import RunLogError, read_runlog
    from ..control.targets import open_replay
    from ..runs.headless import ReplayError, replay_gyro
    try:
        scene = None if args.scene == "none" else load_scene(args.scene or default_scene_path())
        if args.script:
            parse_script(args.script)
        if args.replay:
            if not Path(args.replay).is_file():
                return fail("gui", f"no run log at {args.replay}")
            replay_target, _scene, _start = open_replay(args.replay)
            replay_gyro(args.replay, replay_target.crawler, read_runlog(args.replay), args.gyro)
    except (SceneError, ScriptError, RunLogError, ReplayError) as e:
        return fail("gui", e)
    if target == "twin":
        from ..control.targets import TargetError, check_twin_parts
        try:
            check_twin_parts(args.firmware)
        except TargetError as e:
            return fail("gui", e)
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        return fail("gui", "no display: the GUI needs a window system (set DISPLAY, or run under xvfb-run); "
                            "`crawler sim` is the headless way")
    return run_window(script=args.script, target=target, scene=scene, particles=args.particles, seed=args.seed,
                      out=args.out, map_file=args.map_file, password=args.password, firmware=args.firmware,
                      speed=args.speed, replay=args.replay, gyro=args.gyro)
