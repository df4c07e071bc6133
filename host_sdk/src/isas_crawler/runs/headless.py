"""Headless runs behind `crawler sim` and `crawler replay`: a crawler, a FastSLAM, a Controller, the outputs.

Outputs of a run (interfaces.md): map.png, routes.png, error.png, metrics.json and the run log run.jsonl; beside
them the best particle's map as ROS map_server's map.yaml + map.pgm (formats.rosmap) and the run as run.mcap for
Foxglove (formats.mcaplog). The seed table runs its runs as Dask tasks (isas_crawler.sweep).
"""
from __future__ import annotations

import dataclasses
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from ..errors import CrawlerError
from ..calibration import default_calibration
from ..formats.mcaplog import FrameRecorder, write_mcap
from ..formats.rosmap import RosMap, write_map, write_slam_map
from ..readings import ImuReading
from ..runlog import RunLog, read_runlog, steps as runlog_steps
from ..sim import Scene, SimCrawler, scene_from_dict
from ..slam import FastSLAM, experiment
from ..control import Controller
from ..control.route import Pilot
from ..plots import save_figures

DEFAULT_MAP_M = experiment.DEFAULT_MAP_M  # side of the map around the start when no scene is known (a real robot)
RUN_LOG = "run.jsonl"
RUN_MCAP = "run.mcap"
MAP_YAML = "map.yaml"  # and map.pgm beside it
# `crawler sim`, `crawler demo` and `crawler gui` predict with the IMU's turn (Controller(gyro=True)) unless
# --no-gyro: the robot has the IMU, and in the physical world it takes the final / max error on the table scene from
# 11.7 / 18.3 cm without it to a few cm (docs/slam.md, Figures); --no-gyro gives the report's experiment (the sonar
# and the gait alone)
DEFAULT_GYRO = True
SCAN_READINGS = experiment.SCAN_READINGS  # readings per sonar in a scan (the SDK's scan() default, the report's 10)


def make_slam(particles, calibration=None, start=(0.0, 0.0, 0.0), walls=None, seed=None, likelihood="sonar",
              unknown_heading=None, resolution=0.02, readings=SCAN_READINGS) -> FastSLAM:
    """A FastSLAM whose map frame is the world frame of `start`; the grid covers the walls (when known).

    slam.experiment.make_filter: the filter set-up of the SLAM's accuracy experiment, so the two agree."""
    return experiment.make_filter(particles, calibration, start=start, walls=walls, seed=seed, likelihood=likelihood,
                                  unknown_heading=unknown_heading, resolution=resolution, readings=readings,
                                  size=DEFAULT_MAP_M)


def walk(controller: Controller, route, progress=None, pilot_pose=None) -> list[str]:
    """The initial scan, then every motion of a route, one SLAM step each; returns the motions walked.

    route: motion names, or a Pilot that picks each motion from pilot_pose() (the true pose in a simulation)."""
    controller.start()
    names = []
    steps = route.steps if isinstance(route, PilotRoute) else len(route)
    for i in range(steps):
        name = route.pilot.next(pilot_pose()) if isinstance(route, PilotRoute) else route[i]
        controller.run_motion(name)
        names.append(name)
        if progress is not None:
            progress.update(1)
    return names


@dataclasses.dataclass
class PilotRoute:
    """K motions chosen on the way by a route.Pilot (steered by the true pose: keeps clear of the walls even
    though the crawler drifts; the same seed gives the same route whatever the filter does)."""
    pilot: object
    steps: int


def record_frames(controller: Controller) -> FrameRecorder:
    """Keep the filter's state after every step of `controller` (what write_outputs puts into run.mcap)."""
    rec = FrameRecorder()
    controller.observers.append(rec)
    return rec


def write_outputs(out_dir, controller: Controller, metrics: dict, title="", records=None) -> dict:
    """The three PNGs, metrics.json, map.yaml + map.pgm (the best particle's map), published_map.yaml + .pgm
    (Controller.published_map: rebuilt from the best path and every reading) and, when the controller had a
    FrameRecorder (record_frames), run.mcap of the run log's `records` (default: OUT/run.jsonl's); returns the
    paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = save_figures(out, controller.snapshot(), title=title)
    paths["map_yaml"], paths["map_pgm"] = write_slam_map(out, controller.slam.best_log_odds(), controller.slam.grid)
    published = controller.published_map()
    if published is not None:  # the map a user gets (slam.publish), in map_server's format beside the particle's
        paths["published_map_yaml"], paths["published_map_pgm"] = write_map(
            RosMap.from_ml(published, controller.slam.grid), out / "published_map.yaml")
    recorder = next((o for o in controller.observers if isinstance(o, FrameRecorder)), None)
    if recorder is not None:
        if records is None:
            records = read_runlog(out / RUN_LOG) if (out / RUN_LOG).is_file() else []
        keys = ("particles", "steps", "seed", "scene", "target", "source", "likelihood", "gyro", "log")
        paths["mcap"] = write_mcap(out / RUN_MCAP, records, recorder.frames, recorder.grid,
                                   controller.calibration.beams, {k: metrics[k] for k in keys if k in metrics})
    paths["metrics"] = out / "metrics.json"
    paths["metrics"].write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n")
    return paths


def map_metrics(slam: FastSLAM, walls, start=None, published=None) -> dict:
    """The SLAM's map-quality figures (slam.experiment.map_quality) of the best particle's map against the scene
    rasterised on the filter's grid; map_quality is the share of classified cells that are right. With the
    crawler's start, also the strict figure (map_strict_accuracy: a free cell outside the free space the crawler
    is in is wrong), as the accuracy table judges maps. published (Controller.published_map()): the same figures
    of the published map, as published_map_*."""
    if not walls:
        return {"map_quality": None}
    scene = Scene("walls", [np.asarray(w, float) for w in walls])
    truth = experiment.rasterise(scene, slam.grid)
    inside = experiment.interior(truth, slam.grid, start) if start is not None else None
    m = experiment.map_quality(slam.best_map(), truth, inside)
    if published is not None:
        m.update({"published_" + k: v for k, v in experiment.map_quality(published, truth, inside).items()})
    return {"map_quality": m["map_accuracy"], **m}


def simulate(scene, route, particles=1000, seed=0, likelihood="sonar", unknown_heading_deg=None, out=None,
             calibration=None, progress=None, figures=True, title="", gyro=False,
             physics=None, calibrate_gyro=False) -> tuple[Controller, dict]:
    """One simulated run: SimCrawler in `scene` walking `route` (motion names, or an int K: K motions chosen by a
    Pilot from the true pose), FastSLAM live; writes the outputs to `out` (and route.json, the motions walked).

    unknown_heading_deg: the true start heading is off by a seeded uniform amount within ± this, and the SLAM
    starts with that uniform prior (the report's real crawler never started at exactly 0°). gyro: each step's
    prediction also gets the IMU's turn (Controller), as slam.experiment.run_experiment(gyro=True) does.
    physics: the world (physics.Physics; None: the physical one; Physics.ideal(): the world before issue 13).
    calibrate_gyro: first `crawler calibrate gyro` with the robot of this seed (calibrate.calibrate_gyro_in_world,
    a session of its own), and the controller's calibration takes the fitted scale (GyroZero)."""
    cal = calibration or default_calibration()
    fcal = cal
    if gyro and calibrate_gyro:
        from ..calibrate import calibrate_gyro_in_world
        fcal, fit = calibrate_gyro_in_world(scene, physics, seed=seed, calibration=cal)
    nominal = tuple(float(v) for v in scene.start)
    uh = math.radians(unknown_heading_deg) if unknown_heading_deg else None
    log = RunLog(Path(out) / RUN_LOG) if out is not None else None
    if log is not None:  # the filter's settings: `crawler log convert` replays the same filter over the log
        log.write("start", target="sim", source="sim", particles=int(particles), seed=seed, likelihood=likelihood,
                  unknown_heading_deg=unknown_heading_deg, gyro=bool(gyro), slam_start=list(nominal),
                  **({"gyro_calibration": {"scale": fcal.gyro.scale, "scale_sigma": fcal.gyro.scale_sigma}}
                     if fcal.gyro.calibrated else {}))
    crawler = SimCrawler(scene, seed=seed, calibration=cal, log=log, physics=physics)
    if uh:
        # seeded as slam.experiment does, so `crawler sim` and the SLAM's accuracy table agree run for run
        off = float(np.random.default_rng([int(seed), 7]).uniform(-uh, uh))
        crawler.true_pose = np.array(nominal) + np.array([0.0, 0.0, off])
    slam = make_slam(particles, cal, nominal, scene.walls, seed=seed, likelihood=likelihood, unknown_heading=uh)
    ctl = Controller(crawler, slam, fcal, truth=lambda: crawler.true_pose, walls=scene.walls, gyro=gyro)
    if out is not None and figures:
        record_frames(ctl)
    if isinstance(route, int):
        route = PilotRoute(Pilot(scene, cal, steps=route), route)
    t0 = time.monotonic()
    try:
        names = walk(ctl, route, progress, lambda: crawler.true_pose)
    finally:
        if log is not None:
            log.close()
    metrics = ctl.metrics(seed=seed, scene=scene.name, target="sim", unknown_heading_deg=unknown_heading_deg,
                          world=crawler.physics.describe(),
                          gyro_scale_calibrated=fcal.gyro.scale if fcal.gyro.calibrated else None,
                          wall_s=round(time.monotonic() - t0, 3),
                          **map_metrics(slam, scene.walls, scene.start, ctl.published_map()))
    if out is not None and figures:
        metrics["files"] = {k: str(v) for k, v in write_outputs(out, ctl, metrics, title).items()}
        metrics["files"]["log"] = str(Path(out) / RUN_LOG)
        metrics["files"]["route"] = str(Path(out) / "route.json")
        (Path(out) / "route.json").write_text(json.dumps({"scene": scene.name, "motions": names}, indent=0) + "\n")
        (Path(out) / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n")
    return ctl, metrics


# ---- replay ------------------------------------------------------------------------------------------------

class ReplayError(CrawlerError, ValueError):
    """A run log that cannot be replayed (no scans, unknown motions), or a step it holds no IMU reply for."""


class LogCrawler:
    """A crawler that plays back a recorded run: each motion returns what the robot did, each scan what it
    measured, in the recorded order, so the Controller runs exactly as it did live."""

    def __init__(self, steps, profiles):
        if not steps:
            raise ReplayError("the run log holds no scans: nothing to replay")
        self._steps = list(steps)
        self._i = 0
        self.log = None
        if self._steps[0]["motion"] is not None:
            raise ReplayError("the run log does not start with an initial scan (a scan before any motion)")
        for n, s in enumerate(self._steps[1:], 1):
            if s["motion"] not in profiles:
                raise ReplayError(f"step {n}: motion {s['motion']!r} is not a gait profile; known: "
                                  f"{', '.join(profiles)}")

    @property
    def motions(self) -> list:
        return [s["motion"] for s in self._steps[1:]]

    @property
    def has_truth(self) -> bool:
        return all(s["true_pose"] is not None for s in self._steps)

    @property
    def has_imu(self) -> bool:
        return any(s.get("imu") is not None for s in self._steps[1:])

    def true_pose(self):
        """The recorded true pose of the step whose scan comes next (the controller asks just before scanning)."""
        return self._steps[min(self._i, len(self._steps) - 1)]["true_pose"]

    def initial_true_pose(self):
        return self._steps[0]["true_pose"] if self.has_truth else None

    def close(self):
        """Nothing to release: the log was read whole."""

    def scan(self):
        step = self._steps[self._i]
        self._i += 1
        self._imu_k = 0
        return step["ranges"]

    def imu(self) -> ImuReading:
        """The IMU replies recorded after the scan just played, in order (the reads at rest, then the gyro's turn of
        its motion; a log with fewer replies than reads repeats its last)."""
        step = self._steps[max(self._i - 1, 0)]
        replies = step.get("imus") or ([step["imu"]] if step.get("imu") is not None else [])
        k = getattr(self, "_imu_k", 0)
        self._imu_k = k + 1
        reply = replies[min(k, len(replies) - 1)] if replies else None
        if reply is None:
            raise ReplayError(f"step {self._i - 1}: the run log has no IMU reply after this scan (recorded without "
                              "--gyro?)")
        return ImuReading.from_reply(reply)

    def _walk(self, name):
        nxt = self._steps[self._i]
        if nxt["motion"] != name:
            raise ReplayError(f"replay out of order: log has {nxt['motion']!r}, asked for {name!r}")
        return {"done": nxt["count"], "ms": nxt.get("ms", 0)}

    def __getattr__(self, name):
        if name in ("forward", "backward", "turn_left", "turn_right", "step_left", "step_right"):
            return lambda: self._walk(name)
        raise AttributeError(name)


def open_log(log_path, calibration=None, records=None):
    """(LogCrawler, scene or None, start pose) of a run log: the scene of its first start record that has one;
    the start is the first true pose, else the scene's start, else the origin (a real robot's map frame)."""
    cal = calibration or default_calibration()
    records = read_runlog(log_path) if records is None else records
    scene = None
    for r in records:
        if r["type"] == "start" and isinstance(r.get("scene"), dict):
            scene = scene_from_dict(r["scene"], f"{log_path}: start.scene")
            break
    crawler = LogCrawler(runlog_steps(records), cal.profiles)
    start = crawler.initial_true_pose() or (scene.start if scene else (0.0, 0.0, 0.0))
    return crawler, scene, tuple(float(v) for v in start)


def replay_gyro(log_path, crawler, records, gyro=None) -> bool:
    """Whether a replay of a run log predicts with the gyro: `gyro` if given, else as the run was made (its start
    record), when the log holds the IMU replies for it. ReplayError if the gyro is asked of a log without them."""
    if gyro is None:
        gyro = bool(log_settings(records)["gyro"]) and crawler.has_imu
    if gyro and not crawler.has_imu:
        raise ReplayError(f"{log_path}: no IMU replies after its scans to take the gyro's turn from (a run "
                          "recorded without --gyro)")
    return bool(gyro)


def replay(log_path, particles=1000, seed=0, out=None, likelihood="sonar", calibration=None, progress=None,
           gyro=None, unknown_heading_deg=None, start=None, records=None, frames=False):
    """SLAM over a recorded run log; returns (controller, metrics) and writes the outputs to `out` (run.mcap: the
    log's records with this replay's filter). gyro: predict with the IMU replies the log holds after each scan (a
    run recorded with the gyro); None: as the log's run did (its start record, if the log has the replies). unknown_heading_deg, start: the filter's prior as a `crawler sim
    --unknown-heading` run had it (default: known, at the log's first true pose). frames: keep the filter's
    state after every step (a FrameRecorder among the controller's observers) even without `out`."""
    cal = calibration or default_calibration()
    records = read_runlog(log_path) if records is None else records
    logged = log_settings(records)["gyro_calibration"] if calibration is None else None
    if logged:  # the run's gyro calibration: the replay reads its turns through the same scale
        from ..calibration import GyroCalibration
        cal = dataclasses.replace(cal, gyro=GyroCalibration(float(logged["scale"]), float(logged["scale_sigma"])))
    crawler, scene, log_start = open_log(log_path, cal, records)
    gyro = replay_gyro(log_path, crawler, records, gyro)
    truth = crawler.true_pose if crawler.has_truth else None
    walls = scene.walls if scene else []
    uh = math.radians(unknown_heading_deg) if unknown_heading_deg else None
    slam = make_slam(particles, cal, tuple(start if start is not None else log_start), walls, seed=seed,
                     likelihood=likelihood, unknown_heading=uh)
    ctl = Controller(crawler, slam, cal, truth=truth, walls=walls, gyro=gyro)
    if out is not None or frames:
        record_frames(ctl)
    if progress is not None:
        progress.total = max(len(crawler.motions), 1)
        progress.refresh()
    t0 = time.monotonic()
    walk(ctl, crawler.motions, progress)
    metrics = ctl.metrics(seed=seed, target="replay", log=str(log_path), scene=scene.name if scene else None,
                          wall_s=round(time.monotonic() - t0, 3),
                          **map_metrics(slam, walls, scene.start if scene else None, ctl.published_map()))
    if out is not None:
        metrics["files"] = {k: str(v) for k, v in write_outputs(out, ctl, metrics, "replay", records).items()}
        (Path(out) / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n")
    return ctl, metrics


def log_settings(records) -> dict:
    """The filter a run log was made with, from its start records (particles, seed, likelihood, gyro, the
    unknown start heading and the filter's start): what `crawler log convert` replays. Missing: the defaults of
    `crawler replay`."""
    out = {"particles": 1000, "seed": 0, "likelihood": "sonar", "gyro": False, "unknown_heading_deg": None,
           "start": None, "gyro_calibration": None}
    for r in records:
        if r["type"] == "start" and "particles" in r:
            out.update({k: r[k] for k in ("particles", "seed", "likelihood", "gyro", "unknown_heading_deg")
                        if r.get(k) is not None})
            if r.get("slam_start") is not None:
                out["start"] = tuple(float(v) for v in r["slam_start"])
            if isinstance(r.get("gyro_calibration"), dict):  # `crawler sim --calibrate-gyro`'s fitted scale
                out["gyro_calibration"] = r["gyro_calibration"]
            break
    return out


def log_to_mcap(log_path, mcap_path, progress=None, calibration=None, **settings) -> dict:
    """run.mcap of a run log (`crawler log convert`): its commands, replies, scans and motions, and the filter's
    map, particles and routes from a replay of its SLAM with the settings its start records name (or `settings`:
    particles, seed, likelihood, gyro). Returns what was done: the settings, the steps, and how far the replay's
    estimate strayed from the one the log recorded (0 when the replay reproduced the run)."""
    cal = calibration or default_calibration()
    records = read_runlog(log_path)
    used = log_settings(records)
    used.update({k: v for k, v in settings.items() if v is not None})
    ctl, metrics = replay(log_path, used["particles"], used["seed"], None, used["likelihood"], cal, progress,
                          used["gyro"], used["unknown_heading_deg"], used["start"], records, frames=True)
    recorder = next(o for o in ctl.observers if isinstance(o, FrameRecorder))
    logged = [r["pose"] for r in records if r["type"] == "pose" and r.get("kind") == "estimated"]
    ours = [f.estimate for f in recorder.frames]
    strayed = None
    if len(logged) == len(ours) and ours:
        strayed = float(max(math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(logged, ours)))
    keys = ("particles", "steps", "seed", "scene", "likelihood", "gyro", "log")
    path = write_mcap(mcap_path, records, recorder.frames, recorder.grid, cal.beams,
                      {k: metrics[k] for k in keys if k in metrics})
    return {"mcap": str(path), "settings": used, "steps": metrics["steps"], "estimate_strayed_m": strayed}


# ---- the median table over seeds (the SLAM issue's accuracy table) ----------------------------------------

TABLE_KEYS = ("final_error_m", "max_error_m", "mean_error_m", "map_quality")


def seed_configurations(particles, heading_deg=10.0) -> list[tuple]:
    """(particles, likelihood, unknown heading in degrees) of the seed table's rows."""
    return [(1, "sonar", None), (particles, "sonar", None), (particles, "heuristic", None),
            (particles, "sonar", heading_deg), (particles, "heuristic", heading_deg)]


def seed_run(task) -> dict:
    """One run of the seed table (a Dask task: plain data in, the metrics out)."""
    scene, route, n, seed, likelihood, heading_deg, gyro, calibration, physics = task
    return simulate(scene, route, n, seed, likelihood, heading_deg, out=None, gyro=gyro, calibration=calibration,
                    physics=physics)[1]


def seed_table(scene, route, particles, seeds, base_seed=0, heading_deg=10.0, progress=None,
               gyro=False, scheduler=None, workers=None, calibration=None,
               physics=None) -> tuple[list[dict], object]:
    """Median over `seeds` runs for: 1 particle (odometry), N sonar, N heuristic, and both with the start
    heading unknown by ±heading_deg. Returns one row per configuration and how the runs ran (sweep.Ran): as
    Dask tasks on the scheduler at `scheduler`, else on a LocalCluster of `workers` (default: the machine's
    cores; 1: in this process). The rows are the same whichever way (timings aside)."""
    from ..sweep import run_map
    cal = calibration or default_calibration()
    configs = seed_configurations(particles, heading_deg)
    seed_list = range(base_seed, base_seed + seeds)
    tasks = [(scene, route, n, s, lik, hd, gyro, cal, physics) for n, lik, hd in configs for s in seed_list]
    results, ran = run_map(seed_run, tasks, scheduler=scheduler, workers=workers, progress=progress)
    rows = []
    for i, (n, lik, hd) in enumerate(configs):
        runs = results[i * seeds:(i + 1) * seeds]
        row = {"particles": n, "likelihood": "-" if n == 1 else lik, "unknown_heading_deg": hd, "seeds": seeds}
        for k in TABLE_KEYS:
            vals = [m[k] for m in runs if m.get(k) is not None]
            row[k] = statistics.median(vals) if vals else None
        row["wall_s_per_run"] = statistics.median(m["wall_s"] for m in runs)
        rows.append(row)
    return rows, ran


def format_table(rows, steps) -> str:
    head = (f"median over {rows[0]['seeds']} seeds, {steps} steps\n"
            "particles  likelihood  start heading   final cm   max cm   mean cm   map ok %   s/run\n")

    def cm(v):
        return "     -" if v is None else f"{100 * v:6.1f}"

    lines = []
    for r in rows:
        hd = "known" if not r["unknown_heading_deg"] else f"±{r['unknown_heading_deg']:g}°"
        mq = "     -" if r["map_quality"] is None else f"{100 * r['map_quality']:6.1f}"
        lines.append(f"{r['particles']:>9}  {r['likelihood']:>10}  {hd:>13}     {cm(r['final_error_m'])}   "
                     f"{cm(r['max_error_m'])}    {cm(r['mean_error_m'])}     {mq}   {r['wall_s_per_run']:5.1f}")
    return head + "\n".join(lines)
