"""The report's CSLAM controller: a crawler (any, behind the SDK's API) + a FastSLAM, step by step.

Motions are queued by name; `execute()` sends each as one MOVE through the crawler's named gait method, scans
all four sonars after it, and gives the motion and the scan to the SLAM. The controller keeps the estimated route
(the best particle's pose after every step), the true route where the target knows it (a simulation or the
twin's world; a real robot does not), the error per step, and the run log (isas_crawler.runlog): the crawler
logs its commands, replies, readings, motions and scans; the controller adds the true pose (where the crawler
does not know it itself, e.g. the twin's world) and the estimated pose after every step, so `runlog.steps()`
and `crawler replay` find each motion with its scan. Headless: the GUI, `crawler sim` and `crawler demo` all
drive this class.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import CrawlerError
from ..calibration import PROFILE_NAMES, default_calibration
from ..motion_model import GYRO_REST_READS, GyroZero


@dataclass
class Snapshot:
    """What the figures draw, copied so another thread can draw it while the controller goes on."""
    step: int
    ml_map: np.ndarray            # (H, W) int8: -1 unknown, 0 free, 1 occupied
    extent: tuple                 # (xmin, xmax, ymin, ymax) metres
    particles: np.ndarray         # (N, 3) poses
    est_route: np.ndarray         # (K + 1, 3) the best particle's pose after every step
    true_route: np.ndarray | None  # (K + 1, 3) or None where the target has no ground truth
    errors: np.ndarray | None     # (K + 1,) metres, position error per step
    walls: list = field(default_factory=list)  # scene polylines, when a scene is known
    queue: list = field(default_factory=list)
    neff: float = 1.0
    last_ranges: list = field(default_factory=list)


class Controller:
    """One crawler, one FastSLAM, the routes and the run log.

    truth: a callable returning the true pose [x, y, θ] (world frame) or None when the target has no ground
    truth. The SLAM's map frame should be the world frame for the errors to mean anything: build the FastSLAM
    with start= the true start pose (the report's convention is that both start at the origin).
    """

    def __init__(self, crawler, slam, calibration=None, truth=None, runlog=None, walls=None, gyro=False):
        self.crawler = crawler
        self.gyro = bool(gyro)  # after each one-step MOVE, FastSLAM gets the firmware's summed z rate (IMU turn)
        self.slam = slam
        self.calibration = calibration or default_calibration()
        # with gyro: the z rate's offset, read at rest after every scan, and the calibrated scale (calibrate gyro)
        self.gyro_zero = GyroZero.of(self.calibration)
        self.profiles = self.calibration.profiles
        self.truth = truth
        if runlog is not None and getattr(crawler, "log", None) is None:
            crawler.log = runlog  # one log: the crawler's records and the controller's poses interleaved
        self.runlog = getattr(crawler, "log", None) if runlog is None else runlog
        # a SimCrawler logs its own true pose after every MOVE; the twin's world has to be asked by us
        self._log_truth = truth is not None and not hasattr(crawler, "true_pose")
        self.walls = [np.asarray(w, float).tolist() for w in (walls or [])]
        self.queue: list[str] = []
        self.motions: list[str | None] = []
        self.est_route: list[np.ndarray] = []
        self.true_route: list[np.ndarray] = []
        self.last_ranges: list = []
        self.scans: list[np.ndarray] = []  # every update's readings (metres, NaN: no echo), for published_map()
        self._published = None  # (updates, map): published_map() is rebuilt once per update, not per caller
        self.started = False
        self.elapsed_s = 0.0
        self.observers: list = []  # callables(controller) after every step's record (formats.mcaplog.FrameRecorder)
        self._lock = threading.RLock()

    # -- the queue ------------------------------------------------------------------------------------------
    def enqueue(self, *names: str) -> None:
        for name in names:
            if name not in self.profiles:
                raise ValueError(f"unknown motion {name!r}; known: {', '.join(PROFILE_NAMES)}")
        with self._lock:
            self.queue.extend(names)

    def clear_queue(self) -> None:
        with self._lock:
            self.queue.clear()

    # -- the loop -------------------------------------------------------------------------------------------
    def start(self) -> None:
        """The initial scan: the SLAM maps what it sees from the start pose before any motion."""
        if self.started:
            return
        t0 = time.monotonic()
        self._log("note", text="initial scan")
        ranges, truth = self._scan_and_log()
        self._rest_gyro()
        self._update(ranges)
        self.started = True
        self._record(None, ranges, truth)
        self.elapsed_s += time.monotonic() - t0

    def execute(self, on_step=None, should_stop=None) -> int:
        """Run the queued motions in order; on_step(controller) after each. Returns how many ran.

        A motion whose MOVE fails leaves the queue (a moving command is never retried: it may have run) and the
        error propagates; the motions behind it stay queued. should_stop() → True ends early, keeping the rest.
        """
        self.start()
        n = 0
        while True:
            with self._lock:
                if not self.queue or (should_stop and should_stop()):
                    return n
                name = self.queue.pop(0)
            self.run_motion(name)
            n += 1
            if on_step:
                on_step(self)

    def run_motion(self, name: str) -> None:
        """One step: the MOVE of profile `name`, a scan, predict + update of the SLAM, the routes and the log."""
        if name not in self.profiles:
            raise ValueError(f"unknown motion {name!r}; known: {', '.join(PROFILE_NAMES)}")
        self.start()
        t0 = time.monotonic()
        profile = self.profiles[name]
        reply = getattr(self.crawler, name)()  # one MOVE, logged by the crawler
        steps = _steps_done(reply, profile.move[5])
        try:
            ranges, truth = self._scan_and_log()
        except Exception:
            # the crawler moved but could not measure: keep the prediction so the route stays honest
            self._predict(profile, steps, None)
            self._record(name, [None] * len(self.last_ranges or [0] * 4), self._true_pose(), updated=False)
            raise
        # the gyro's sum is read after the scan: the firmware sums IMU_YAW_SETTLE_MS past the gait
        self._rest_gyro()
        turn = self._measured_turn() if self.gyro and steps == 1 else None
        if turn is None:
            self._predict(profile, steps, None)
        else:  # less the zero rate, through the calibrated scale, with what GyroZero knows of its error
            d = _duration(reply)
            turn = self.gyro_zero.correct(turn, d)
            self._predict(profile, steps, turn, self.gyro_zero.turn_sigma(turn, d))
        self._update(ranges)
        self._record(name, ranges, truth)
        self.elapsed_s += time.monotonic() - t0

    def _update(self, ranges):
        self.slam.update(ranges)
        self.scans.append(np.array([np.nan if r is None else r for r in ranges], dtype=float))

    def _predict(self, profile, steps, turn, turn_sigma=None):
        for _ in range(steps):
            self.slam.predict(profile, turn=turn, turn_sigma=turn_sigma)

    def _rest_gyro(self):
        """With gyro: GYRO_REST_READS IMU readings while the crawler stands, for the z rate's offset (GyroZero);
        an IMU that does not answer leaves the estimate as it was (a note in the log)."""
        if not self.gyro:
            return
        try:
            for _ in range(GYRO_REST_READS):
                self.gyro_zero.rest(self.crawler.imu())
        except CrawlerError as e:
            self._log("note", text=f"no gyro zero rate at this rest: {e}")

    def _measured_turn(self):
        """The last MOVE's heading change from the IMU (rad); None, with a note in the log, from a firmware
        without the sum or an IMU that does not answer (the step then goes on the gait model alone)."""
        try:
            turn = self.crawler.imu().turn
        except CrawlerError as e:
            self._log("note", text=f"no gyro turn for this step: {e}")
            return None
        if turn is None:
            self._log("note", text="no gyro turn for this step: the firmware's IMU reply has no yaw_cdeg")
        return turn

    def _scan_and_log(self):
        """(ranges, true pose or None): the true pose first (the twin's world settles), then the scan. Reads are
        retried by the crawler itself (the SDK retries what moves nothing)."""
        truth = self._true_pose()
        if truth is not None and self._log_truth:
            self._log("pose", kind="true", pose=[float(v) for v in truth])
        return [_range(r) for r in self.crawler.scan()], truth

    def _true_pose(self):
        if self.truth is None:
            return None
        p = self.truth()
        return None if p is None else np.asarray(p, float).copy()

    def _record(self, name, ranges, truth, updated=True) -> None:
        est = np.array(self.slam.estimate, float)  # the weighted mean pose (FastSLAM.estimate)
        with self._lock:
            self.motions.append(name)
            self.est_route.append(est)
            if truth is not None:
                self.true_route.append(truth)
            self.last_ranges = list(ranges)
        self._log("pose", kind="estimated", pose=[float(v) for v in est], step=len(self.est_route) - 1,
                  neff=float(self.slam.neff), updated=updated)
        for observe in self.observers:
            observe(self)

    def _log(self, type_, **fields):
        if self.runlog is not None:
            self.runlog.write(type_, **fields)

    # -- results --------------------------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Motions done (the initial scan is step 0)."""
        return max(len(self.est_route) - 1, 0)

    @property
    def has_truth(self) -> bool:
        return self.truth is not None

    def errors(self) -> np.ndarray | None:
        """Position error of the filter's estimate (FastSLAM.estimate) per step (metres), or None without ground truth."""
        with self._lock:
            if not self.true_route or len(self.true_route) != len(self.est_route):
                return None
            t, e = np.array(self.true_route), np.array(self.est_route)
        return np.hypot(t[:, 0] - e[:, 0], t[:, 1] - e[:, 1])

    def metrics(self, **extra) -> dict:
        """interfaces.md's metrics.json: particles, steps, final/max/mean error (null without truth), seed, ..."""
        err = self.errors()
        m = {"particles": int(self.slam.n), "steps": self.steps,
             "final_error_m": None, "max_error_m": None, "mean_error_m": None,
             "seed": extra.pop("seed", None), "likelihood": getattr(self.slam, "likelihood", None),
             "resamples": int(getattr(self.slam, "n_resamples", 0)), "slam_and_robot_s": round(self.elapsed_s, 3),
             "gyro": self.gyro}
        if err is not None and len(err):
            m.update(final_error_m=float(err[-1]), max_error_m=float(err.max()), mean_error_m=float(err.mean()))
            t = np.array(self.true_route)
            m["heading_error_final_rad"] = float(abs(math.remainder(t[-1, 2] - self.est_route[-1][2], 2 * math.pi)))
        m.update(extra)
        return m

    def published_map(self) -> np.ndarray | None:
        """The map a user gets (slam.publish.rebuild_map): rebuilt from the best particle's path and every
        reading of the run, as GMapping publishes its map; -1 unknown, 0 free, 1 occupied. None before the first
        scan. The particles keep localising on their own maps (snapshot().ml_map is the best one's)."""
        from ..slam.publish import rebuild_map
        with self._lock:
            scans = list(self.scans)
        if not scans:
            return None
        if self._published is None or self._published[0] != len(scans):  # the path changes only with an update
            path = self.slam.best_path[1:]  # [0] is the prior before the first scan: one pose per update after it
            self._published = (len(scans), rebuild_map(self.slam.grid, path[-len(scans):], scans, self.slam.beams))
        return self._published[1]

    def snapshot(self) -> Snapshot:
        with self._lock:
            est = np.array(self.est_route).reshape(-1, 3)
            true = np.array(self.true_route).reshape(-1, 3) if self.true_route else None
            queue, ranges = list(self.queue), list(self.last_ranges)
        err = self.errors()
        return Snapshot(step=self.steps, ml_map=self.slam.best_map(), extent=tuple(self.slam.grid.extent),
                        particles=self.slam.poses.copy(), est_route=est, true_route=true, errors=err,
                        walls=[list(w) for w in self.walls], queue=queue, neff=float(self.slam.neff),
                        last_ranges=ranges)


def _range(reading):
    """A scan entry as metres or None (no echo): SonarReading.value, or a plain number."""
    if reading is None:
        return None
    v = getattr(reading, "value", reading)
    if v is None:
        return None
    v = float(v)
    return None if math.isnan(v) else v


def _duration(reply) -> float:
    """A MOVE's duration (s) from its reply (MoveResult, or the reply's dict with "ms"); 0 when it has none."""
    if isinstance(reply, dict):
        ms = reply.get("ms")
        return float(ms) / 1000.0 if isinstance(ms, (int, float)) else 0.0
    return float(getattr(reply, "duration", 0.0) or 0.0)


def _steps_done(reply, per_step: int) -> int:
    """Whole profile steps the firmware completed (a STOP can cut a MOVE short): the reply's "done" movements
    over the profile's movements per step."""
    done = reply.get("done") if isinstance(reply, dict) else getattr(reply, "done", None)
    return 1 if done is None else int(done) // max(int(per_step), 1)
