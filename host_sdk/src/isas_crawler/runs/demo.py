"""`crawler demo`: the project's main job, end to end through the real firmware.

The twin runs the firmware ELF in simavr behind the emulated Yún in the default scene; the SDK walks the
default route over REST (Crawler.connect(twin.url)), FastSLAM runs live after every step, the true route comes
from the twin's world. Writes map.png, routes.png, error.png, metrics.json and the run log to `out`, and prints
what it is doing and a summary. If the twin cannot start it says which make target builds what is missing.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..errors import CrawlerError
from ..calibration import default_calibration
from ..runlog import RunLog
from ..sim import default_scene_path, load_route, load_scene
from ..control import Controller, targets
from ..progress import progress_bar
from . import headless

DEFAULT_OUT = Path("out") / "demo"
DEFAULT_SPEED = 4.0  # rig time / wall time: the ~110-motion route takes about 12 min of robot time
DEFAULT_GYRO = headless.DEFAULT_GYRO  # the demo predicts with the IMU's turn, as crawler sim does (headless.py)
GYRO_CALIBRATION_LOG = "gyro_calibration.jsonl"  # --calibrate-gyro: the calibration's commands, beside the run log


def default_route_path(scene_path) -> Path:
    p = Path(scene_path)
    return p.with_name(p.stem + ".route.json")


def run_demo(out=DEFAULT_OUT, scene_path=None, route_path=None, particles=1000, steps=None, speed=DEFAULT_SPEED,
             seed=0, firmware=None, rig=None, say=None, progress_stream=None, gyro=DEFAULT_GYRO,
             physics=None, calibrate_gyro=False, gyro_turns=None, gyro_series=None) -> dict:
    """Run the demo; returns the metrics (with the files written). Raises targets.TargetError if the twin
    cannot start. gyro: each step's prediction also gets the IMU's turn, the firmware's sum of the twin's gyro
    (Controller(gyro=True)). physics: the twin's world (physics.Physics; None: the physical one). calibrate_gyro:
    first calibrate_gyro_in_twin (`crawler calibrate gyro` through the firmware, at the start), and the controller
    predicts with the fitted scale; the crawler is then put back at the start for the route (gyro_turns,
    gyro_series: the calibration's, default calibrate.GYRO_TURNS and GYRO_SERIES; its commands and replies go to
    GYRO_CALIBRATION_LOG beside the run log)."""
    say = say or (lambda text: print(f"demo: {text}", flush=True))
    t_start = time.monotonic()
    cal = default_calibration()
    scene_path = Path(scene_path) if scene_path else default_scene_path()
    route_path = Path(route_path) if route_path else default_route_path(scene_path)
    scene = load_scene(scene_path)
    names = load_route(route_path)
    if steps is not None:
        names = names[:max(int(steps), 0)]
    out = Path(out)
    elf, rig_bin = targets.check_twin_parts(firmware, rig)
    say(f"scene {scene_path} ({len(scene.walls)} walls), route {route_path} ({len(names)} motions)")
    say(f"starting the digital twin: {elf} in simavr ({rig_bin}), speed ×{speed:g} …")
    out.mkdir(parents=True, exist_ok=True)
    log = RunLog(out / headless.RUN_LOG)
    start = dict(target="twin", scene=scene.to_dict(), seed=seed, particles=particles, source="demo",
                 firmware=str(elf), speed=speed, gyro=bool(gyro))
    calibrating = bool(gyro and calibrate_gyro)
    if not calibrating:
        log.write("start", **start)
    t0 = time.monotonic()
    target = targets.open_twin(scene, seed, speed, elf, rig_bin, cal, log=log, physics=physics)
    world = target.twin.world.physics.describe()  # the twin is stopped before the metrics are written
    try:
        twin_s = time.monotonic() - t0
        say(f"twin up in {twin_s:.1f} s; REST at {target.twin.url}/arduino/")
        gyro_fit = None
        if calibrating:
            say("calibrating the gyro in the twin: whole turns in place at the start …")
            # its commands go to a log of their own: the run log is the route's, from its initial scan, as a
            # replay reads it; its start record names the fitted scale (headless.log_settings)
            run_log, target.crawler.log = target.crawler.log, RunLog(out / GYRO_CALIBRATION_LOG)
            try:
                cal, gyro_fit = calibrate_gyro_in_twin(target, scene, seed, cal, gyro_turns, gyro_series)
            finally:
                target.crawler.log.close()
                target.crawler.log = run_log
            log.write("start", **start, gyro_calibration={"scale": cal.gyro.scale,
                                                          "scale_sigma": cal.gyro.scale_sigma})
            say(f"gyro scale error {gyro_fit.scale * 100:+.3f} % ± {gyro_fit.scale_sigma * 100:.3f} %; "
                "the crawler is back at the start")
        slam = headless.make_slam(particles, cal, scene.start, scene.walls, seed=int(seed))
        ctl = Controller(target.crawler, slam, cal, truth=target.truth, walls=scene.walls, gyro=gyro)
        headless.record_frames(ctl)
        say(f"walking {len(names)} motions over REST; after each: scan (4 sonars × 10 readings), "
            + ("the IMU's turn, " if gyro else "") + f"FastSLAM step with {particles} particles")
        progress = progress_bar(len(names), "demo", file=progress_stream)
        t1 = time.monotonic()
        ctl.start()

        def note(c):
            e = c.errors()
            return f"error {100 * e[-1]:.1f} cm" if e is not None else ""

        failure = None
        try:
            for name in names:
                ctl.run_motion(name)
                progress.set_postfix_str(note(ctl), refresh=False)
                progress.update(1)
        except CrawlerError as e:
            # keep what was done: the figures and the log of the steps before the failure are still written
            failure = f"step {ctl.steps + 1} ({names[ctl.steps]}) failed: {e}"
            say(failure)
        walk_s = time.monotonic() - t1
        progress.close()
    finally:
        target.close()
        log.close()
    say("writing the figures …")
    metrics = ctl.metrics(seed=seed, target="twin", source="demo", scene=scene.name, speed=speed,
                          world=world, gyro_scale_calibrated=None if gyro_fit is None else gyro_fit.scale,
                          **headless.map_metrics(ctl.slam, scene.walls, scene.start, ctl.published_map()),
                          twin_start_s=round(twin_s, 2), walk_s=round(walk_s, 2))
    paths = headless.write_outputs(out, ctl, metrics, "demo")
    paths["log"] = out / headless.RUN_LOG
    metrics["files"] = {k: str(v) for k, v in paths.items()}
    metrics["total_s"] = round(time.monotonic() - t_start, 2)
    metrics["failure"] = failure
    paths["metrics"].write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n")
    return metrics


def calibrate_gyro_in_twin(target, scene, seed=0, calibration=None, turns=None, series=None):
    """`crawler calibrate gyro` through the firmware in a running twin (targets.open_twin): the crawler turns in
    place from the scene's start, a simulated operator reads the twin's world (calibrate.HeadingReader on the
    target's truth), and the crawler is put back at the start (as an operator carries it), which the twin's
    world takes (World.set_pose). Returns (the calibration with the fitted gyro scale, the fit). The twin's
    gyro is the part of its seed on the same day (no session change: calibrated just before the run)."""
    from .. import calibrate
    cal = calibration or default_calibration()
    series = calibrate.collect_gyro(target.crawler, calibrate.HeadingReader(target.truth, seed),
                                    calibrate.GYRO_TURNS if turns is None else turns,
                                    calibrate.GYRO_SERIES if series is None else series)
    fit = calibrate.fit_gyro(series)
    target.twin.world.set_pose(scene.start)
    return calibrate.with_gyro(cal, fit), fit


def summary(metrics) -> str:
    def cm(v):
        return "n/a" if v is None else f"{100 * v:.1f} cm"
    f = metrics["files"]
    mq = metrics.get("map_quality")
    return "\n".join([
        f"demo done: {metrics['steps']} steps through the firmware in the twin, {metrics['particles']} particles"
        + (", with the gyro" if metrics.get("gyro") else ""),
        f"  position error: final {cm(metrics['final_error_m'])}, max {cm(metrics['max_error_m'])}, "
        f"mean {cm(metrics['mean_error_m'])}" + (f"; map cells right {100 * mq:.1f} %" if mq is not None else "")
        + (f", strict {100 * metrics['map_strict_accuracy']:.1f} %" if metrics.get("map_strict_accuracy") is not None
           else "")
        + (f"; published map strict {100 * metrics['published_map_strict_accuracy']:.1f} %"
           if metrics.get("published_map_strict_accuracy") is not None else ""),
        f"  time: {metrics['total_s']:.0f} s (twin start {metrics['twin_start_s']:.1f} s, "
        f"walk + SLAM {metrics['walk_s']:.0f} s at twin speed ×{metrics['speed']:g})",
        f"  pictures: {f['map']}  {f['routes']}  {f['error']}",
        f"  metrics:  {f['metrics']}   run log: {f['log']}",
    ])


def _physics(args):
    from ..physics import physics_from_options
    return physics_from_options(getattr(args, "ideal", False), getattr(args, "physics_off", None))


def main_demo(args) -> int:
    try:
        metrics = run_demo(args.out, args.scene, args.route, args.particles, args.steps, args.speed, args.seed,
                           args.firmware, args.rig, gyro=DEFAULT_GYRO if args.gyro is None else args.gyro,
                           physics=_physics(args), calibrate_gyro=args.calibrate_gyro)
    except targets.TargetError as e:
        print(f"crawler demo: {e}", file=sys.stderr)
        return 1
    print(summary(metrics), flush=True)
    if metrics["failure"]:
        print(f"crawler demo: the walk stopped early: {metrics['failure']}", file=sys.stderr)
        return 1
    return 0
