"""The report's simulated experiment: SimCrawler walks a route in a scene, FastSLAM follows it from the scans.

Used by `crawler sim` and by the accuracy table in docs/slam.md (`python -m isas_crawler.slam.accuracy`).
"""
from __future__ import annotations

import dataclasses
import math
import time
from types import SimpleNamespace
from dataclasses import dataclass, field

import numpy as np

from .beams import range_array
from .fastslam import Contact, FastSLAM
from ..kinematics import BODY_RADIUS
from ..motion_model import GYRO_REST_READS, GyroZero
from .grid import FREE, OCCUPIED, UNKNOWN, GridSpec, to_tiles
from .publish import MapModel, rebuild_map
from .sensor_model import Sensor, SensorModel

MAP_MARGIN = 0.3  # metres of map around the scene's walls: sonar hits on the outer walls stay inside the grid
SCAN_READINGS = 10  # readings per sonar in a scan (the SDK's scan() default, the report's 10)
DEFAULT_MAP_M = 4.0  # side of the map around the start when no walls are known (a real robot)
# The filter's opening angle of the HC-SR04's beam: the piston's two-way pattern is −6 dB at ±16° and a facing
# wall is heard out to about ±20° (acoustics.py), against the datasheet's nominal 15°; chosen on the physical
# world's table scene, seeds 10-11 (docs/slam.md, "Physical world"); None in make_filter: the calibration's.
FILTER_CONE = math.radians(30.0)


@dataclass
class ExperimentResult:
    true_poses: np.ndarray  # (K + 1, 3): the start, then after every motion
    est_poses: np.ndarray  # (K + 1, 3): the filter's estimate at each step (FastSLAM.estimate: the weighted mean)
    best_poses: np.ndarray  # (K + 1, 3): the best particle's pose at each step
    best_path: np.ndarray  # (K + 1, 3): the final best particle's ancestry (smoothed by resampling)
    errors: np.ndarray  # (K + 1,) metres, |est - true| in position
    motions: list[str]
    metrics: dict
    grid: GridSpec
    best_map: np.ndarray  # -1 unknown / 0 free / 1 occupied
    truth_map: np.ndarray  # the scene rasterised: 1 a wall passes through the cell, else 0
    slam: FastSLAM = field(repr=False)
    scans: list = field(default_factory=list, repr=False)  # every update's readings (metres, NaN: no echo)
    published_map: np.ndarray | None = None  # publish.rebuild_map from best_path and scans: the map a user gets


def rasterise(scene, grid: GridSpec) -> np.ndarray:
    """1 where a wall segment passes through the cell, else 0 (points along each segment every res / 4)."""
    out = np.zeros(grid.shape, dtype=np.int8)
    for a, b in scene.segments:
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / (grid.res / 4))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        p = a + t * (b - a)
        r, c = grid.world_to_cell(p[:, 0], p[:, 1])
        ok = grid.contains(r, c)
        out[r[ok], c[ok]] = 1
    return out


def _dilate(a: np.ndarray) -> np.ndarray:
    """1 where a or one of its 8 neighbours is 1."""
    out = a.copy()
    p = np.pad(a, 1)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            out |= p[1 + di:p.shape[0] - 1 + di, 1 + dj:p.shape[1] - 1 + dj]
    return out


def interior(truth: np.ndarray, grid: GridSpec, start) -> np.ndarray:
    """Cells reachable from `start` without crossing a wall cell (4-connected flood fill over the rasterised
    scene): the free space a sonar can see. Outside the room and inside an obstacle are not interior."""
    r, c = grid.world_to_cell(np.array([start[0]]), np.array([start[1]]))
    inside = np.zeros(truth.shape, dtype=bool)
    if not grid.contains(r, c)[0] or truth[r[0], c[0]]:
        return inside
    inside[r[0], c[0]] = True
    open_ = truth == 0
    while True:  # grows by one cell a pass: a 200-cell map takes a few hundred cheap passes
        grown = inside.copy()
        grown[1:] |= inside[:-1]
        grown[:-1] |= inside[1:]
        grown[:, 1:] |= inside[:, :-1]
        grown[:, :-1] |= inside[:, 1:]
        grown &= open_
        if np.array_equal(grown, inside):
            return inside
        inside = grown


def map_quality(ml: np.ndarray, truth: np.ndarray, inside: np.ndarray | None = None) -> dict:
    """Share of the classified cells (not unknown) that agree with the rasterised scene, and its parts.

    Occupied is right within one cell of a wall (the grid's own quantisation), free is right off the walls;
    wall recall: share of the wall cells the map has seen with an occupied cell within one cell.
    inside (interior()): the strict figure, map_strict_accuracy, also counts a free cell wrong when it lies
    outside the free space the crawler is in (behind a wall, inside an obstacle)."""
    near = _dilate(truth)
    known = ml != UNKNOWN
    occ = ml == OCCUPIED
    free = ml == FREE
    right = (occ & (near == 1)) | (free & (truth == 0))
    n_known = int(known.sum())
    strict = {}
    if inside is not None:
        right_strict = (occ & (near == 1)) | (free & inside)
        strict = {"map_strict_accuracy": float(right_strict.sum() / n_known) if n_known else 0.0,
                  "map_free_outside": int((free & ~inside & (truth == 0)).sum())}
    walls_seen = (truth == 1) & _dilate(known.astype(np.int8)).astype(bool)
    occ_near = _dilate(occ.astype(np.int8)).astype(bool)
    return {
        "map_cells_known": n_known,
        "map_accuracy": float(right.sum() / n_known) if n_known else 0.0,
        "map_free_accuracy": float((free & (truth == 0)).sum() / max(1, int(free.sum()))),
        "map_occupied_precision": float((occ & (near == 1)).sum() / max(1, int(occ.sum()))),
        "map_wall_recall": float((walls_seen & occ_near).sum() / max(1, int(walls_seen.sum()))),
        **strict,
    }


PRIOR_MAPS = ("truth", "walls", "free")
PRIOR_Q = 60  # log-odds steps of a prior map's cells: p = 0.95 occupied, 0.05 free


def set_prior_map(slam: FastSLAM, scene, kind: str) -> None:
    """Give every particle the scene as its map (run_experiment's prior_map)."""
    if kind not in PRIOR_MAPS:
        raise ValueError(f"prior_map must be one of {PRIOR_MAPS}, got {kind!r}")
    truth = rasterise(scene, slam.grid)
    q = np.zeros(truth.shape, dtype=np.int8)
    if kind in ("truth", "walls"):
        q[truth == 1] = PRIOR_Q
    if kind == "truth":
        q[truth == 0] = -PRIOR_Q
    if kind == "free":
        q[_dilate(truth) == 0] = -PRIOR_Q
    slam.maps[:] = to_tiles(q) if slam.backend == "numba" else q


def particle_spread(slam: FastSLAM, true_pose) -> tuple[float, float]:
    """How far the particle set is from the truth: the nearest particle's position error, and the error within
    which half the weight lies (the weighted median). The first says whether the set still holds the truth, the
    second how wide the filter's own belief is around it."""
    e = np.hypot(slam.poses[:, 0] - true_pose[0], slam.poses[:, 1] - true_pose[1])
    order = np.argsort(e, kind="stable")
    cw = np.cumsum(slam.weights[order])
    half = order[min(int(np.searchsorted(cw, 0.5 * cw[-1])), len(order) - 1)]
    return float(e[order[0]]), float(e[half])


BELIEF_LEVEL = 0.9  # belief_quantile: an honest belief has the truth beyond this share of the weight 10 % of the time


def belief_quantile(slam: FastSLAM, true_pose) -> float:
    """How much of the weight lies nearer the weighted mean position than the truth does. If the particle set is
    an honest belief, this is uniform over steps and seeds (the truth is beyond BELIEF_LEVEL of the weight at 10 %
    of the steps); an overconfident filter has the truth beyond nearly all of its particles most of the time."""
    m = slam.mean_pose
    d = np.hypot(slam.poses[:, 0] - m[0], slam.poses[:, 1] - m[1])
    return float(slam.weights[d < math.hypot(true_pose[0] - m[0], true_pose[1] - m[1])].sum())


def make_filter(particles: int, calibration=None, *, start=(0.0, 0.0, 0.0), walls=None, seed=None,
                likelihood: str = "sonar", unknown_heading: float | None = None, resolution: float = 0.02,
                readings: int = SCAN_READINGS, average_noise: bool = True, model=None, best_by: str = "lineage",
                size: float = DEFAULT_MAP_M, body_radius: float | None = BODY_RADIUS,
                cone: float | None = FILTER_CONE, proposal=None, gyro_model=None,
                gait_model=None, ess_floor: float | None = None) -> FastSLAM:
    """The experiment's FastSLAM, also behind `crawler sim` and `crawler replay` (runs.headless), so they run one filter.

    The map frame is the world frame of `start`; the grid covers the walls and the start plus MAP_MARGIN, or is
    `size` metres around the start when no walls are known. A scan value is the mean of `readings` pings, so
    its noise is a single reading's over sqrt(readings) (average_noise=False keeps a single reading's). body_radius:
    the map-aware motion model (FastSLAM), on by default with the crawler's body (sim.BODY_RADIUS): walls stop the
    real and the simulated crawler, so each particle's own walls stop it too; None turns it off. cone: the
    filter's opening angle of every beam (rad; FILTER_CONE; None: the calibration's). proposal: a
    slam.proposal.Proposal (default: the motion model for the four sonars, docs/slam.md). gyro_model, gait_model,
    ess_floor: FastSLAM's gyro, gait and ess_floor (per-particle motion-error states, adaptive tempering; off by
    default: measured no better in the physical world, docs/slam.md "Session 8")."""
    from ..calibration import default_calibration

    cal = calibration or default_calibration()
    n_avg = math.sqrt(max(1, int(readings))) if average_noise else 1.0
    noise = SimpleNamespace(sigma0=cal.sonar_noise.sigma0 / n_avg, k=cal.sonar_noise.k / n_avg)
    grid = GridSpec.around(start[0], start[1], size, resolution)
    pts = [np.asarray(w, float).reshape(-1, 2) for w in (walls or [])]
    if pts:
        pts = np.concatenate(pts + [np.asarray(start[:2], float)[None]])
        lo, hi = pts.min(0) - MAP_MARGIN, pts.max(0) + MAP_MARGIN
        grid = GridSpec.from_extent(lo[0], lo[1], hi[0], hi[1], resolution)
    sensor = Sensor(noise=noise, model=model or SensorModel(), likelihood=likelihood)
    if cone is not None:  # the filter's beams: the calibration's, opened to `cone`
        cal = dataclasses.replace(cal, beams=tuple(dataclasses.replace(b, cone=float(cone)) for b in cal.beams))
    return FastSLAM(particles, cal, sensor=sensor, grid=grid, start=tuple(start), seed=seed,
                    unknown_heading=unknown_heading, best_by=best_by,
                    contact=None if body_radius is None else Contact(body_radius), proposal=proposal,
                    gyro=gyro_model, gait=gait_model, ess_floor=ess_floor)


def run_experiment(scene=None, route=None, particles: int = 1000, seed: int = 0, likelihood: str = "sonar",
                   unknown_heading: float | None = None, calibration=None, resolution: float = 0.02,
                   readings: int = 10, model=None, on_step=None, average_noise: bool = True,
                   best_by: str = "lineage", prior_map: str | None = None, gyro: bool = False, physics=None,
                   filter_calibration=None, cone: float | None = FILTER_CONE, proposal=None,
                   map_model: MapModel | None = None, gyro_model=None, gait_model=None, ess_floor=None,
                   gyro_sigma: float | None = None, calibrate_gyro: bool = False) -> ExperimentResult:
    """Walk `route` (profile names; default scenes/table.route.json) in `scene` (default scenes/table.json).

    unknown_heading: the true start heading is off by an offset drawn uniformly in +-unknown_heading (from the
    seed), and the filter's prior on it has the same width. on_step(k, sim, slam) is called after every step.
    prior_map: a diagnostic that separates localisation from mapping: every particle starts with the scene
    rasterised into its map ("truth": walls occupied and the rest free; "walls": only the walls; "free": only the
    free cells away from the walls), at PRIOR_Q log-odds steps; None: the empty map of a real first run.
    gyro: the filter also gets each motion's heading change as an integrated z gyro measures it
    (SimCrawler's IMU reply after the scan, motion_model.GYRO_TURN_SIGMA), less the gyro's offset measured at rest
    (motion_model.GyroZero: GYRO_REST_READS IMU readings after every scan), not in the report's experiment; the
    true path is the same.
    physics: the world (physics.Physics; None: the physical world, as SimCrawler's; Physics.ideal(): the world
    of the report's experiment, which the accuracy tables of sessions 1-4 measured).
    filter_calibration: the filter's calibration when it differs from the robot's true one (`calibration`, which
    the world walks by): e.g. calibrate.calibrate_gait_in_world's fit of the gait in the physical world.
    map_model: the published map's model (publish.MapModel; None: its defaults). The metrics' map_* figures are
    the best particle's own map (what the filter localises on); published_map_* are the map rebuilt at the end
    from the best particle's path and every reading (publish.rebuild_map, GMapping's way), the map a user gets.
    gyro_model, gait_model, ess_floor: as make_filter's. gyro_sigma: the white error of a gyro turn the filter is
    told (None: what the SDK knows of each turn, GyroZero.turn_sigma: its zero rate's spread at rest, the
    calibration's scale_sigma, GYRO_TURN_FLOOR, as Controller does; until session 10 the ideal world told its
    crawler.gyro_sigma and the physical world took motion_model.GYRO_TURN_SIGMA, the assumed 0.3°).
    calibrate_gyro: with gyro, first `crawler calibrate gyro` in the world (calibrate.calibrate_gyro_in_world: the
    same robot, its gyro the part of this seed, on a session of its own, turning in place at the scene's start,
    read by a simulated operator): the filter's calibration gets the fitted scale, which GyroZero divides every
    turn by; without it the filter's calibration's own gyro (Calibration.gyro; the package's: uncalibrated).
    """
    from .. import sim as simmod
    from ..calibration import default_calibration

    scene = scene if scene is not None else simmod.load_scene(simmod.default_scene_path())
    if route is None:
        route = simmod.load_route(simmod.SCENES_DIR / "table.route.json")
    route = list(route)
    cal = calibration or default_calibration()
    fcal = filter_calibration or cal
    if gyro and calibrate_gyro:
        from ..calibrate import calibrate_gyro_in_world, with_gyro
        fcal = with_gyro(fcal, calibrate_gyro_in_world(scene, physics, seed=seed, calibration=cal)[1])
    crawler = simmod.SimCrawler(scene, seed=seed, calibration=cal, physics=physics)
    start = np.array(scene.start, dtype=float)
    if unknown_heading:
        offset = np.random.default_rng([seed, 7]).uniform(-unknown_heading, unknown_heading)
        crawler.true_pose = start + np.array([0.0, 0.0, offset])
    slam = make_filter(particles, fcal, start=start, walls=scene.walls, seed=seed,
                       likelihood=likelihood, unknown_heading=unknown_heading, resolution=resolution,
                       readings=readings, average_noise=average_noise, model=model, best_by=best_by, cone=cone,
                       proposal=proposal, gyro_model=gyro_model, gait_model=gait_model,
                       ess_floor=ess_floor)
    grid = slam.grid
    if prior_map is not None:
        set_prior_map(slam, scene, prior_map)
    # the turn's error: what GyroZero knows of it (GyroZero.turn_sigma, as Controller takes it), unless told
    told = gyro_sigma
    zero = GyroZero.of(fcal)  # with gyro: the z rate's offset read at rest after every scan, the calibrated scale

    def rest():
        for _ in range(GYRO_REST_READS if gyro else 0):
            zero.rest(crawler.imu())

    t0 = time.perf_counter()
    scan = crawler.scan(readings)
    scans = [range_array(scan, slam.beams.shape[0])]
    slam.update(scan)
    rest()
    true_poses = [crawler.true_pose]
    est = [slam.estimate]
    est_best = [slam.best_pose]
    spread = [particle_spread(slam, crawler.true_pose)]
    belief = [belief_quantile(slam, crawler.true_pose)]
    if on_step:
        on_step(0, crawler, slam)
    for k, name in enumerate(route, 1):
        moved = crawler.walk(name)
        scan = crawler.scan(readings)
        scans.append(range_array(scan, slam.beams.shape[0]))
        rest()
        # the firmware's sum, in its 0.01° steps, as Controller reads it, less the offset measured at rest
        turn = zero.correct(crawler.imu().turn, moved.duration) if gyro else None
        turn_sigma = told if told is not None or not gyro else zero.turn_sigma(turn, moved.duration)
        slam.step(name, scan, turn=turn, turn_sigma=turn_sigma, duration=GyroZero.summed_seconds(moved.duration))
        true_poses.append(crawler.true_pose)
        est.append(slam.estimate)
        est_best.append(slam.best_pose)
        spread.append(particle_spread(slam, crawler.true_pose))
        belief.append(belief_quantile(slam, crawler.true_pose))
        if on_step:
            on_step(k, crawler, slam)
    spread = np.array(spread)
    elapsed = time.perf_counter() - t0
    true_poses = np.array(true_poses)
    est = np.array(est)
    errors = np.hypot(est[:, 0] - true_poses[:, 0], est[:, 1] - true_poses[:, 1])
    est_best = np.array(est_best)
    best_err = np.hypot(est_best[:, 0] - true_poses[:, 0], est_best[:, 1] - true_poses[:, 1])
    path = slam.best_path[1:]  # [0] is the prior before the first scan
    path_err = np.hypot(path[:, 0] - true_poses[:, 0], path[:, 1] - true_poses[:, 1])
    ml = slam.best_map()
    truth = rasterise(scene, grid)
    inside = interior(truth, grid, scene.start)
    published = rebuild_map(grid, path, scans, slam.beams, map_model)
    heading_err = np.abs((est[:, 2] - true_poses[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    metrics = {
        "particles": int(particles),
        "steps": len(route),
        "final_error_m": float(errors[-1]),
        "max_error_m": float(errors.max()),
        "mean_error_m": float(errors.mean()),
        "seed": seed,
        "likelihood": likelihood,
        "unknown_heading_rad": float(unknown_heading or 0.0),
        "prior_map": prior_map,
        "gyro": bool(gyro),
        "gyro_scale_calibrated": float(fcal.gyro.scale) if fcal.gyro.calibrated else None,
        "final_heading_error_rad": float(heading_err[-1]),
        "best_particle_final_error_m": float(best_err[-1]),
        "best_particle_max_error_m": float(best_err.max()),
        "path_max_error_m": float(path_err.max()),
        "nearest_particle_max_error_m": float(spread[:, 0].max()),
        "half_weight_max_error_m": float(spread[:, 1].max()),
        "truth_beyond_belief_share": float(np.mean(np.array(belief[1:]) > BELIEF_LEVEL)) if particles > 1 else None,
        "path_mean_error_m": float(path_err.mean()),
        "resamples": slam.n_resamples,
        "stopped_at_walls": slam.n_stopped,
        "seconds": elapsed,
        "scene": scene.name,
        "world": crawler.physics.describe(),
        "final_heading_error_deg": float(np.degrees(heading_err[-1])),
        "max_heading_error_deg": float(np.degrees(heading_err.max())),
        **map_quality(ml, truth, inside),
        **{"published_" + k: v for k, v in map_quality(published, truth, inside).items()},
    }
    return ExperimentResult(true_poses, est, est_best, path, errors, route, metrics, grid, ml, truth, slam, scans,
                            published)
