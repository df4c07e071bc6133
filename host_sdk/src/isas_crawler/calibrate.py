"""Calibration procedures (the report's sec. 6.3 and 6.2): sonar noise from readings at known distances, gait
profiles' mean steps and covariances from measured displacements. Results go into the calibration file."""
from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration import PROFILE_NAMES, Calibration, CalibrationError, MotionProfile, SonarNoise
from .kinematics import wrap
from .readings import reduce_readings

# The report's procedure: 20 measurements × 10 readings at 2, 10, 20, …, 100, 150, 200 cm.
REPORT_DISTANCES = (0.02, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.5, 2.0)
MIN_GAIT_SAMPLES = 3

CalibrationInputError = CalibrationError  # its name here until 0.1: measurements that cannot be fitted


# ---- sonar --------------------------------------------------------------------------------------------------

def sonar_table(readings: dict[float, list], k: float = 3.0) -> list[dict]:
    """Per known distance: readings, echo share, mean and spread of the raw readings, mean after the outlier rule."""
    rows = []
    for d in sorted(readings):
        raw = list(readings[d])
        valid = np.array([r for r in raw if r is not None], dtype=float)
        if valid.size < 2:
            rows.append({"distance": d, "n": len(raw), "echo": int(valid.size), "mean": None, "std": None,
                         "filtered_mean": None, "bias": None})
            continue
        filt = reduce_readings(0, raw, "sigma", k)
        rows.append({"distance": d, "n": len(raw), "echo": int(valid.size), "mean": float(valid.mean()),
                     "std": float(valid.std(ddof=1)), "filtered_mean": filt.mean, "bias": float(valid.mean() - d)})
    return rows


def fit_sonar_noise(table: list[dict]) -> SonarNoise:
    """Least-squares fit of std = sigma0 + k·distance (both kept ≥ 0) over the distances where at least 90 % of
    the readings had an echo: near the range limit missing echoes cut the spread short."""
    pts = [(r["distance"], r["std"]) for r in table if r["std"] is not None and r["echo"] >= 0.9 * r["n"]]
    if len(pts) < 2 or len({d for d, _ in pts}) < 2:
        raise CalibrationError("sonar: need readings with echoes at two or more distances")
    d, s = np.array(pts).T
    k, sigma0 = np.polyfit(d, s, 1)
    if sigma0 < 0:
        sigma0, k = 0.0, float(np.dot(d, s) / np.dot(d, d))
    if k < 0:
        sigma0, k = float(s.mean()), 0.0
    return SonarNoise(float(sigma0), float(k))


def collect_sonar(crawler, distances, sensor=0, repeats=20, readings=10, place=None) -> dict[float, list]:
    """Take `repeats` requests of `readings` pings at each distance; place(d) is called first (a prompt to the
    operator, or moving a wall in a simulated scene)."""
    out = {}
    for d in distances:
        if place is not None:
            place(d)
        raw = []
        for _ in range(repeats):
            raw += crawler.sonar(sensor, readings).raw
        out[float(d)] = raw
    return out


def read_sonar_csv(path) -> dict[float, list]:
    """distance_m,reading_m rows (an empty reading = no echo) → {distance: [readings]}."""
    out: dict[float, list] = {}
    for n, row in _csv_rows(path, ("distance_m", "reading_m")):
        try:
            d = float(row["distance_m"])
            r = None if row["reading_m"].strip() == "" else float(row["reading_m"])
        except ValueError as e:
            raise CalibrationError(f"{path}:{n}: numbers expected, got {row}") from e
        out.setdefault(d, []).append(r)
    return out


def write_sonar_csv(readings: dict[float, list], path):
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["distance_m", "reading_m"])
        for d, raw in readings.items():
            w.writerows([d, "" if r is None else r] for r in raw)


def with_sonar_noise(cal: Calibration, noise: SonarNoise) -> Calibration:
    return dataclasses.replace(cal, sonar_noise=noise)


# ---- gait ---------------------------------------------------------------------------------------------------

def body_step(before, after) -> np.ndarray:
    """The body-frame step (dx, dy, dθ) that takes world pose `before` to `after` (inverse of compose)."""
    x, y, th = before
    c, s = math.cos(th), math.sin(th)
    wx, wy = after[0] - x, after[1] - y
    return np.array([c * wx + s * wy, -s * wx + c * wy, float(wrap(after[2] - th))])


def fit_gait(measured: dict[str, np.ndarray]) -> dict[str, tuple[tuple, tuple]]:
    """Per profile: (mean, covariance) of measured body-frame steps, an (M, 3) array each, M ≥ 3."""
    out = {}
    for name, steps in measured.items():
        a = np.asarray(steps, dtype=float).reshape(-1, 3)
        if name not in PROFILE_NAMES:
            raise CalibrationError(f"gait: unknown profile {name!r} (have {', '.join(PROFILE_NAMES)})")
        if len(a) < MIN_GAIT_SAMPLES:
            raise CalibrationError(f"gait: {name} has {len(a)} measurements, need {MIN_GAIT_SAMPLES}")
        cov = np.cov(a.T)
        out[name] = (tuple(float(v) for v in a.mean(axis=0)), tuple(tuple(float(v) for v in r) for r in cov))
    return out


def with_gait(cal: Calibration, fitted) -> Calibration:
    profiles = dict(cal.profiles)
    for name, (mean, cov) in fitted.items():
        profiles[name] = MotionProfile(name, profiles[name].move, mean, cov)
    return dataclasses.replace(cal, profiles=profiles)


def read_gait_csv(path) -> dict[str, np.ndarray]:
    """profile,dx_m,dy_m,dtheta_rad rows (body frame at the step's start) → {profile: (M, 3) array}."""
    out: dict[str, list] = {}
    for n, row in _csv_rows(path, ("profile", "dx_m", "dy_m", "dtheta_rad")):
        try:
            step = [float(row[k]) for k in ("dx_m", "dy_m", "dtheta_rad")]
        except ValueError as e:
            raise CalibrationError(f"{path}:{n}: numbers expected, got {row}") from e
        out.setdefault(row["profile"].strip(), []).append(step)
    return {k: np.array(v) for k, v in out.items()}


def write_gait_csv(measured: dict[str, np.ndarray], path):
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["profile", "dx_m", "dy_m", "dtheta_rad"])
        for name, steps in measured.items():
            w.writerows([name, *map(float, s)] for s in steps)


def collect_gait(crawler, name, repeats=20, measure=None) -> np.ndarray:
    """Walk one profile `repeats` times; measure() returns each step's body-frame displacement (an operator's
    tape measure, or the simulated crawler's true pose)."""
    steps = []
    for _ in range(repeats):
        getattr(crawler, name)()
        steps.append(np.asarray(measure(), dtype=float))
    return np.array(steps)


SIM_ROOM = 0.15  # metres of room beyond the body's radius that the next simulated step must have


def sim_step_meter(sim):
    """measure() for a SimCrawler: the true body-frame step since the last call. When the crawler comes within
    SIM_ROOM of a wall (walls stop it), it is put back where the calibration began, as an operator carries the
    real one back to the middle of the table, so no measured step is cut short by a wall."""
    from .sim import clearance

    home = sim.true_pose
    last = [home]

    def measure():
        now = sim.true_pose
        step = body_step(last[0], now)
        if clearance(sim.scene.segments, now[:2]) < sim.body_radius + SIM_ROOM:
            sim.true_pose = now = home
        last[0] = now
        return step
    return measure


def calibrate_gait_in_world(scene, physics=None, seed=0, calibration: Calibration | None = None, repeats=20,
                            profiles=PROFILE_NAMES) -> Calibration:
    """`crawler calibrate gait --target sim://SCENE` as a function: walk each profile `repeats` times in a
    SimCrawler of `scene` in `physics` (the world's walking errors: the surface's bias is the scene's), measure each
    true step (sim_step_meter) and fit; returns the calibration with the fitted profiles."""
    from .sim import SimCrawler
    cal = calibration
    crawler = SimCrawler(scene, seed=seed, calibration=cal, physics=physics)
    cal = crawler.calibration
    measured = {}
    for name in profiles:
        measured[name] = collect_gait(crawler, name, repeats, sim_step_meter(crawler))
    return with_gait(cal, fit_gait(measured))


# ---- gyro ---------------------------------------------------------------------------------------------------
# The z gyro's scale error (its sensitivity, ±3 % on the datasheet) is the part's: the SDK cannot see it at rest,
# and uncorrected it misreads every turn by the same share (1 % of a route's 400° is 4°). The procedure: the
# operator sets the crawler's straight edge against a reference edge (a ruler taped to the table), the crawler
# turns in place with the turn profile until the firmware's summed turns (each less the zero rate read at rest
# before and after it, as on a run: motion_model.GyroZero) come to a whole number of full turns, and the operator
# reads how far past the reference edge it stands (a protractor: counter-clockwise positive). The true turn is that
# reading plus the whole turns the gyro counted; series alternate left and right turns, so a zero rate left over
# by GyroZero (the same sign either way) is told apart from the scale (the opposite sign).
GYRO_TURNS = 2  # whole turns in place per series
GYRO_SERIES = 4  # series, alternately turn_left and turn_right
GYRO_PROFILES = ("turn_left", "turn_right")
# The operator's alignment at the start and reading at the end, each off by this much (1σ): a set square against
# the body's edge and a protractor. The simulated operator (heading_reader) draws it; the fit weights by it.
HEADING_READ_SIGMA = math.radians(0.5)
GYRO_READ_STREAM = 0x6B12  # the simulated operator's reading errors: random stream [seed, GYRO_READ_STREAM]


@dataclass(frozen=True)
class GyroSeries:
    """One series of the gyro's calibration: profile turned `moves` times; seconds: the span the firmware summed
    the z rate over (GyroZero.summed_seconds, added); gyro: the summed turns less the zero rate read at rest (rad,
    the raw scale: GyroZero with scale 0); true: the turn the operator read (rad)."""
    profile: str
    moves: int
    seconds: float
    gyro: float
    true: float


@dataclass(frozen=True)
class GyroFit:
    """fit_gyro's result: the scale error (gyro = (1 + scale) · true + rate · seconds) and the zero rate GyroZero
    left (rad/s, 0 when every series turned one way), with their standard errors; chi2: the weighted residual per
    degree of freedom (None without one)."""
    scale: float
    scale_sigma: float
    rate: float
    rate_sigma: float
    series: int
    chi2: float | None


class HeadingReader:
    """The simulated operator of the gyro's calibration: start() sets the reference edge where the crawler stands
    (truth() -> the true pose), off by read_sigma; read() is the true heading's angle from it, (-π, π], read off by
    read_sigma again. For SimCrawler (its true_pose) and the twin (its world's pose, targets.open_twin's truth)."""

    def __init__(self, truth, seed=None, read_sigma: float = HEADING_READ_SIGMA):
        self.truth = truth
        self.read_sigma = float(read_sigma)
        self.rng = np.random.default_rng([int(seed), GYRO_READ_STREAM] if isinstance(seed, (int, np.integer))
                                         else None)
        self.reference = None

    def _heading(self):
        return float(np.asarray(self.truth(), dtype=float)[2]) + self.read_sigma * float(self.rng.standard_normal())

    def start(self):
        self.reference = self._heading()

    def read(self) -> float:
        return float(wrap(self._heading() - self.reference))


def collect_gyro(crawler, reader, turns: int = GYRO_TURNS, series: int = GYRO_SERIES, profiles=GYRO_PROFILES,
                 on_move=None) -> list[GyroSeries]:
    """Run the gyro's calibration: `series` series of `turns` whole turns in place (profiles in turn); reader:
    start() when the crawler stands at the reference edge, read() -> its heading past the edge (rad) at the end
    (HeadingReader, or an operator's prompt). GYRO_REST_READS IMU readings at every rest give GyroZero the zero
    rate; each movement's turn is the IMU's sum read after them. on_move(series, moves, summed) after each MOVE."""
    from .motion_model import GYRO_REST_READS, GyroZero
    if int(turns) < 1 or int(series) < 1:
        raise CalibrationError(f"gyro: turns and series must be >= 1, got {turns!r} and {series!r}")
    zero = GyroZero()  # scale 0: the raw scale is what is fitted
    out = []

    def rest():
        reading = None
        for _ in range(GYRO_REST_READS):
            reading = crawler.imu()
            zero.rest(reading)
        return reading

    for k in range(int(series)):
        name = profiles[k % len(profiles)]
        step = abs(float(crawler.calibration.profiles[name].mean[2]))
        if step <= 0:
            raise CalibrationError(f"gyro: profile {name} does not turn (its mean dθ is 0)")
        goal = 2 * math.pi * int(turns)
        most = int(3 * goal / step) + 10  # a turn profile that turns a third of its calibration is broken
        reader.start()
        rest()
        total = seconds = 0.0
        moves = 0
        while abs(total) < goal - step / 2:
            result = getattr(crawler, name)()
            reading = rest()
            if reading.turn is None:
                raise CalibrationError("gyro: the firmware's IMU reply has no yaw sum (yaw_cdeg)")
            total += zero.correct(reading.turn, result.duration)
            seconds += GyroZero.summed_seconds(result.duration)
            moves += 1
            if on_move is not None:
                on_move(k, moves, total)
            if moves >= most:
                raise CalibrationError(f"gyro: {moves} x {name} summed only {math.degrees(total):.0f} deg of "
                                       f"{math.degrees(goal):.0f}")
        reading = float(reader.read())
        true = reading + 2 * math.pi * round((total - reading) / (2 * math.pi))
        out.append(GyroSeries(name, moves, seconds, float(total), float(true)))
    return out


def fit_gyro(series, read_sigma: float = HEADING_READ_SIGMA, move_sigma: float | None = None) -> GyroFit:
    """Weighted least squares of gyro − true = scale · true + rate · seconds over the series, each weighted by its
    error: the operator's two readings (read_sigma each) and each movement's own (move_sigma, default
    motion_model.GyroResidual's white_sigma); the rate only when series turned both ways. Standard errors from
    those weights, scaled up by the residual's chi² per degree of freedom when it exceeds 1."""
    from .motion_model import GyroResidual
    move_sigma = GyroResidual().white_sigma if move_sigma is None else float(move_sigma)
    s = list(series)
    if not s:
        raise CalibrationError("gyro: no series to fit")
    true = np.array([x.true for x in s])
    if np.any(np.abs(true) < math.pi):
        raise CalibrationError("gyro: every series must turn at least half a turn")
    secs = np.array([x.seconds for x in s])
    y = np.array([x.gyro for x in s]) - true
    var = 2 * read_sigma ** 2 + np.array([x.moves for x in s]) * move_sigma ** 2
    both = bool(np.any(true > 0) and np.any(true < 0))
    a = np.column_stack([true, secs]) if both else true[:, None]
    w = 1.0 / var
    normal = a.T @ (a * w[:, None])
    cov = np.linalg.inv(normal)
    p = cov @ (a.T @ (w * y))
    dof = len(s) - a.shape[1]
    chi2 = float(np.sum(w * (y - a @ p) ** 2) / dof) if dof > 0 else None
    if chi2 is not None and chi2 > 1:
        cov = cov * chi2
    rate, rate_sigma = (float(p[1]), float(math.sqrt(cov[1, 1]))) if both else (0.0, 0.0)
    return GyroFit(float(p[0]), float(math.sqrt(cov[0, 0])), rate, rate_sigma, len(s), chi2)


def with_gyro(cal: Calibration, fit: GyroFit) -> Calibration:
    from .calibration import GyroCalibration
    return dataclasses.replace(cal, gyro=GyroCalibration(fit.scale, fit.scale_sigma))


def read_gyro_csv(path) -> list[GyroSeries]:
    """profile,moves,seconds,gyro_rad,true_rad rows (one per series) → [GyroSeries]."""
    out = []
    for n, row in _csv_rows(path, ("profile", "moves", "seconds", "gyro_rad", "true_rad")):
        try:
            out.append(GyroSeries(row["profile"].strip(), int(row["moves"]), float(row["seconds"]),
                                  float(row["gyro_rad"]), float(row["true_rad"])))
        except ValueError as e:
            raise CalibrationError(f"{path}:{n}: numbers expected, got {row}") from e
    return out


def write_gyro_csv(series, path):
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["profile", "moves", "seconds", "gyro_rad", "true_rad"])
        w.writerows([x.profile, x.moves, x.seconds, x.gyro, x.true] for x in series)


def calibrate_gyro_in_world(scene, physics=None, seed=0, calibration: Calibration | None = None,
                            turns: int = GYRO_TURNS, series: int = GYRO_SERIES,
                            read_sigma: float = HEADING_READ_SIGMA) -> tuple[Calibration, GyroFit]:
    """`crawler calibrate gyro --target sim://SCENE --seed SEED` as a function: the robot of `seed` (its gyro is the
    part physics.Gyro draws for that seed), at a calibration of its own (session 1: physics.Gyro's sensitivity
    moves with the day's temperature), turns in place at the scene's start, read by a simulated operator
    (HeadingReader, read_sigma); returns the calibration with the fitted gyro scale, and the fit."""
    from .sim import SimCrawler
    crawler = SimCrawler(scene, seed=seed, calibration=calibration, physics=physics, gyro_session=1)
    s = collect_gyro(crawler, HeadingReader(lambda: crawler.true_pose, seed, read_sigma), turns, series)
    fit = fit_gyro(s, read_sigma)
    return with_gyro(crawler.calibration, fit), fit


def _csv_rows(path, columns):
    try:
        f = Path(path).open(newline="")
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read ({e.strerror})") from e
    with f:
        reader = csv.DictReader(f)
        missing = [c for c in columns if c not in (reader.fieldnames or [])]
        if missing:
            raise CalibrationError(f"{path}: missing column(s) {', '.join(missing)} (need {', '.join(columns)})")
        rows = list(enumerate(reader, 2))
    if not rows:
        raise CalibrationError(f"{path}: no rows")
    return rows

