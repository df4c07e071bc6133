"""Grid-based FastSLAM (Rao-Blackwellised particle filter): a thin class owning plain arrays, the work in kernels."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..kinematics import CONTACT_STEP, wrap
from ..motion_model import GYRO_TURN_SIGMA, GaitResidual, GyroResidual
from . import kernels, proposal as proposal_kernels, reference
from . import end_points as end_point_kernels
from .end_points import EndPoints
from .beams import B_ANGLE, B_K, B_MAX, B_SIGMA0, B_TAN_HALF, B_X, B_Y, BEAM_COLS, beam_array, range_array
from .grid import TILE, GridSpec, from_tiles, ml_map, zeros_aligned, zeros_maps
from .proposal import Motion, Proposal, scan_ends
from .sensor_model import LIKELIHOODS, MODE_MAP_ONLY, Sensor

RESAMPLE_THRESHOLD = 0.5  # resample when the normalised ESS 1 / (N sum w^2) falls below this
STATE_SHRINK_H = 0.2  # Liu-West kernel width of the motion-error states at resampling (FastSLAM._shrink_resample)
BLOCK_Q = 20  # map-aware motion: cells at or above this (p = 0.73, a wall seen a few times) stop a body


@dataclass(frozen=True)
class Contact:
    """The map-aware motion model (Probabilistic Robotics, sec. 5.5): each particle's body, a disc of
    body_radius metres, stops where it would touch a cell of its own map with q >= block_q, as walls stop the real
    and the simulated crawler (sim.move_with_contact)."""

    body_radius: float
    block_q: int = BLOCK_Q

    def __post_init__(self):
        if not (math.isfinite(self.body_radius) and self.body_radius > 0):
            raise ValueError(f"body_radius must be > 0 metres, got {self.body_radius!r}")
        if not 1 <= int(self.block_q) <= 127:
            raise ValueError(f"block_q must lie in [1, 127], got {self.block_q!r}")


def motion_mean_cov(motion, profiles=None):
    """(mean (3,), cov (3, 3)) from a MotionProfile-like object, a (mean, cov) pair or a profile name."""
    if isinstance(motion, str):
        if not profiles or motion not in profiles:
            raise ValueError(f"unknown motion profile {motion!r}; known: {sorted(profiles or ())}")
        motion = profiles[motion]
    if hasattr(motion, "mean") and hasattr(motion, "cov"):
        mean, cov = motion.mean, motion.cov
    else:
        try:
            mean, cov = motion
        except (TypeError, ValueError) as e:
            raise ValueError("motion must be a profile, a profile name or a (mean, cov) pair") from e
    mean = np.asarray(mean, dtype=np.float64).reshape(-1)
    cov = np.asarray(cov, dtype=np.float64)
    if mean.shape != (3,) or cov.shape != (3, 3) or not np.all(np.isfinite(mean)) or not np.all(np.isfinite(cov)):
        raise ValueError(f"motion mean must be 3 finite values and cov 3x3, got {mean.shape} and {cov.shape}")
    if not np.allclose(cov, cov.T, atol=1e-12):
        raise ValueError("motion covariance must be symmetric")
    return mean, cov


def condition_on_turn(mean, cov, turn, sigma):
    """The step's Gaussian N(mean, cov) given a measurement turn = dθ + v, v ~ N(0, sigma²) (a gyro's integrated
    heading change): the Kalman update of the step with an observation of its third component. Returns (mean,
    cov); the translation moves too when cov correlates it with dθ."""
    mean = np.asarray(mean, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    s = cov[2, 2] + sigma * sigma
    if s <= 0.0:  # a noise-free step and a perfect gyro: nothing to update
        return mean.copy(), cov.copy()
    k = cov[:, 2] / s
    innovation = float(wrap(turn - mean[2]))
    cov_post = cov - np.outer(k, cov[2, :])
    return mean + k * innovation, 0.5 * (cov_post + cov_post.T)


GROW_MARGIN = 2.0  # metres a growing grid adds beyond a scan's reach on the side it left (at least)
GROW_SHARE = 0.1  # or this share of the grid's longer side, when that is more (0.25 left the Intel log's final
# grid 1.6 times as wide as its scans' extent, 2,016 x 2,072 cells for 1,234 x 1,234)


def _inverse(chol):
    """The inverse of L L^T for the motion density; components without noise get a tiny variance instead."""
    cov = chol @ chol.T
    return np.linalg.inv(cov + np.eye(3) * 1e-12)


def cholesky_psd(cov):
    """Lower factor L with L L^T = cov; zero rows allowed (a noise-free component)."""
    w, v = np.linalg.eigh(cov)
    if w.min() < -1e-12 * max(1.0, abs(w.max())):
        raise ValueError("motion covariance must be positive semi-definite")
    try:
        return np.linalg.cholesky(cov + np.eye(3) * 1e-18)
    except np.linalg.LinAlgError:
        return v @ np.diag(np.sqrt(np.clip(w, 0.0, None)))


def scan_extent(poses, b, z, model, res):
    """((xmin, ymin), (xmax, ymax)): a box holding every cell the scan (b: beams.beam_array, z: its ranges) can
    touch from any of the poses (N, 3), for kernels.scan_update with the SensorModel model. Each beam is the sector
    of its cone from the sensor out to its reach (an echo at z: z + its band + cap_k of its sigma, so the cells
    the likelihood reads are inside too; a no-echo: min(max_range, noecho_free_range)) plus two cells; the box
    holds its two edge points, the sensor, and the sector's extreme in x or y where the cone spans that axis."""
    echo = np.isfinite(z) & (z < b[:, B_MAX])
    zz = np.where(echo, z, 0.0)
    sigma = b[:, B_SIGMA0] + b[:, B_K] * zz
    band = np.maximum(np.maximum(model.band_min, model.band_k * sigma), 0.5 * res)
    sigma_e = np.sqrt(sigma * sigma + model.cell_var * res * res)
    reach = np.where(echo, zz + band + model.cap_k * sigma_e, np.minimum(b[:, B_MAX], model.noecho_free_range))
    reach = reach + 2 * res
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    sx = poses[:, 0:1] + c * b[:, B_X] - s * b[:, B_Y]  # (N, B) sensor positions
    sy = poses[:, 1:2] + s * b[:, B_X] + c * b[:, B_Y]
    a = poses[:, 2:3] + b[:, B_ANGLE]
    half = np.arctan(b[:, B_TAN_HALF])
    xs, ys = [sx, sx + reach * np.cos(a - half), sx + reach * np.cos(a + half)], [sy, sy + reach * np.sin(a - half),
                                                                                  sy + reach * np.sin(a + half)]
    for points, apex, sign, direction in ((xs, sx, 1.0, 0.0), (xs, sx, -1.0, math.pi), (ys, sy, 1.0, 0.5 * math.pi),
                                          (ys, sy, -1.0, -0.5 * math.pi)):
        spans = np.abs(reference.wrap_angle(direction - a)) <= half  # the cone spans this axis' direction
        if spans.any():
            points.append(np.where(spans, apex + sign * reach, apex))
    x, y = np.stack(xs), np.stack(ys)
    return np.array([x.min(), y.min()]) - 2 * res, np.array([x.max(), y.max()]) + 2 * res


class FastSLAM:
    """N particles, each a pose, a log-weight and its own int8 log-odds map.

    calibration: an isas_crawler.calibration.Calibration (beams, sonar noise and motion profiles). sensor: a
    sensor_model.Sensor (beams, their noise, the SensorModel, the likelihood); what it leaves None comes from the
    calibration. grid: the map's GridSpec (default GridSpec.around the start, 4 m at 2 cm). Poses are in the map
    frame, whose origin is the given start pose's frame (the report's convention is start=(0, 0, 0)).
    unknown_heading: half-width (rad) of a uniform prior on the start heading. contact: the map-aware motion model
    (Contact); None: the plain motion model. proposal: how particles move and are weighted (proposal.Proposal:
    by default the scan-matching proposal for dense scans such as a laser's, the motion model for a few sonars).
    A grid with grow=True (the default grid's) grows by whole tiles when a scan reaches past it. backend "numba" runs kernels.py, "reference" the slow reference.py
    (same results, for tests and benchmarks). best_by "lineage": the best particle has the highest total
    log-likelihood of its ancestry (GMapping's weightSum); "weight": the highest current weight.
    gyro: the gyro's systematic errors as per-particle states (motion_model.GyroResidual: each particle reads a
    gyro turn through its own scale and rate error, resampled with it); None: a gyro turn's error is independent
    per movement (turn_sigma only). gait: the walk's systematic errors as per-particle states
    (motion_model.GaitResidual: a stride scale and a sideways drift); None: the calibration's step as it is.
    ess_floor: adaptive tempering (one scan may not collapse the set): when a scan's likelihoods would take the
    normalised ESS below ess_floor, they are raised to the power beta < 1 that leaves it at ess_floor
    (self.beta: the last scan's); None: every scan at full weight.
    end_points: how GMapping's loop stores each map's mean end points: "tiles" (end_points.EndPoints: 8 x 8 tiles
    allocated on a cell's first end point and shared copy-on-write between a particle and its resampled copies) or
    "dense" (a plain (H, W, 3) int16 grid per particle, 6 bytes a cell; the same results, for tests and
    benchmarks; the reference backend always keeps plain grids).
    """

    def __init__(self, n_particles: int, calibration=None, *, sensor: Sensor | None = None,
                 grid: GridSpec | None = None, start: Sequence[float] = (0.0, 0.0, 0.0), seed=None,
                 unknown_heading: float | None = None, contact: Contact | None = None,
                 proposal: Proposal | None = None, backend: str = "numba", best_by: str = "lineage",
                 gyro: GyroResidual | None = None, gait: GaitResidual | None = None,
                 ess_floor: float | None = None, end_points: str = "tiles"):
        if int(n_particles) < 1:
            raise ValueError(f"n_particles must be >= 1, got {n_particles}")
        sensor = sensor or Sensor()
        if best_by not in ("lineage", "weight"):
            raise ValueError(f"best_by must be 'lineage' or 'weight', got {best_by!r}")
        self.best_by = best_by
        if backend not in ("numba", "reference"):
            raise ValueError(f"backend must be 'numba' or 'reference', got {backend!r}")
        if end_points not in ("tiles", "dense"):
            raise ValueError(f"end_points must be 'tiles' or 'dense', got {end_points!r}")
        self.end_points = end_points if backend == "numba" else "dense"
        self.n = int(n_particles)
        self.profiles = dict(getattr(calibration, "profiles", {}) or {})
        beams, noise = sensor.beams, sensor.noise
        if beams is None and calibration is not None:
            beams = calibration.beams
        if noise is None and calibration is not None:
            noise = calibration.sonar_noise
        self._noise = noise
        self.beams = beam_array(beams, noise) if beams is not None else None
        self.sensor = sensor
        self.model = sensor.model
        self.likelihood = sensor.likelihood
        self.mode = LIKELIHOODS[sensor.likelihood]
        self._arrays = {m: sensor.model.arrays(m) for m in (self.mode, MODE_MAP_ONLY)}
        start = np.asarray(start, dtype=np.float64).reshape(-1)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError("start must be a finite (x, y, theta)")
        self.grid = grid or GridSpec.around(start[0], start[1], grow=True)
        self.proposal = proposal or Proposal()
        self._settings = self.proposal.vector()
        self._pending = None  # (poses before, Motion) of the last predict, for the scan-matching proposal
        self.n_matched = 0  # particles whose scan match succeeded, over all updates
        self.hits = None  # proposal "gmapping": each map's mean end points, from the first scan (end_points
        # "tiles": an end_points.EndPoints, copy-on-write tiles; "dense" and the reference: (N, H, W, 3) int16 grids)
        self.n_grown = 0  # times the grid grew
        self.rng = np.random.default_rng(seed)
        self._k = kernels if backend == "numba" else reference
        self.backend = backend
        self.poses = np.tile(start, (self.n, 1))
        if unknown_heading:
            if not 0 < unknown_heading <= math.pi:
                raise ValueError("unknown_heading must lie in (0, pi]")
            self.poses[:, 2] = reference.wrap_angle(start[2] + self.rng.uniform(-unknown_heading, unknown_heading,
                                                                               self.n))
        self.gyro = gyro
        self.gyro_scale = self.gyro_rate = None  # (N,): each particle's gyro scale error and rate error (rad/s)
        if gyro is not None:
            self.gyro_scale = self.rng.normal(0.0, gyro.scale_sigma, self.n)
            self.gyro_rate = self.rng.normal(0.0, gyro.rate_sigma, self.n)
        self.gait = gait
        self.gait_scale = self.gait_side = None  # (N,): each particle's stride scale error and drift (m/m)
        if gait is not None:
            self.gait_scale = self.rng.normal(0.0, gait.scale_sigma, self.n)
            self.gait_side = self.rng.normal(0.0, gait.side_sigma, self.n)
        if ess_floor is not None and not 0 < ess_floor < RESAMPLE_THRESHOLD:
            # below the resampling threshold: a tempered scan resamples, so the next one starts from equal weights
            raise ValueError(f"ess_floor must lie in (0, {RESAMPLE_THRESHOLD}) or be None, got {ess_floor!r}")
        self.ess_floor = ess_floor
        self.beta = 1.0
        self.log_weights = np.zeros(self.n)
        self.log_score = np.zeros(self.n)  # the lineage's total log-likelihood, kept through resampling
        # numba: tiled (N, L) maps (grid.to_tiles); reference: plain (N, H, W) grids
        if backend == "numba":
            self.maps = zeros_maps(self.n, self.grid.height, self.grid.width)
        else:
            self.maps = np.zeros((self.n,) + self.grid.shape, dtype=np.int8)
        self._loglik = np.zeros(self.n)
        self._best = 0
        self.neff = 1.0
        self.n_resamples = 0
        self.n_updates = 0
        self.contact = contact
        self.n_stopped = 0  # particles the map-aware motion model stopped at a wall, over all steps
        self._factors = {}  # profile name -> (mean, Cholesky factor of its covariance)
        self._history = [self.poses.copy()]  # poses per step, after resampling
        self._parents = [np.arange(self.n)]  # slot of each particle's ancestor in the step before

    # -- filter steps -------------------------------------------------------------------------------------------
    def predict(self, motion, turn: float | None = None, turn_sigma: float | None = None,
                duration: float | None = None) -> None:
        """Sample every pose from the motion model (body-frame delta ~ N(mean, cov), translate then rotate).

        turn: the step's heading change as measured by a gyro (rad; SimCrawler.measured_turn), with standard
        deviation turn_sigma (None: the gyro states' white_sigma, or GYRO_TURN_SIGMA without them): the proposal
        then samples the step given that measurement (condition_on_turn). It says the same of every particle's
        step, so it leaves the weights alone. With gyro states (FastSLAM's gyro), turn_sigma is the white part
        alone and particle i conditions on the turn it reads through its own
        errors, (turn - rate_i · duration) / (1 + scale_i); duration: the seconds the gyro summed the turn over
        (GyroZero.correct's), over which the rate errors walk on (None: no rate error this movement)."""
        if turn_sigma is None:
            turn_sigma = self.gyro.white_sigma if self.gyro is not None else GYRO_TURN_SIGMA
        if turn is not None:
            turn = float(turn)
            if not (math.isfinite(turn) and math.isfinite(turn_sigma) and turn_sigma >= 0):
                raise ValueError(f"turn must be finite and turn_sigma >= 0, got {turn!r}, {turn_sigma!r}")
            if duration is not None and not (math.isfinite(duration) and duration >= 0):
                raise ValueError(f"duration must be finite and >= 0 seconds, got {duration!r}")
            prior_mean, prior_cov = motion_mean_cov(motion, self.profiles)
            mean, cov = condition_on_turn(prior_mean, prior_cov, turn, turn_sigma)
            chol = cholesky_psd(cov)
        elif isinstance(motion, str) and motion in self._factors:
            mean, chol = self._factors[motion]
            prior_mean = mean
        else:
            mean, cov = motion_mean_cov(motion, self.profiles)
            chol = cholesky_psd(cov)
            prior_mean = mean
            if isinstance(motion, str):  # a profile name: its factor is the same every step
                self._factors[motion] = (mean, chol)
        means = None
        if self.gait is not None or (turn is not None and self.gyro is not None):
            means = self._particle_means(prior_mean, prior_cov if turn is not None else None, turn, turn_sigma,
                                         float(duration or 0.0))
        eps = self.rng.standard_normal((self.n, 3))
        self._pending = (self.poses.copy(), Motion(mean, _inverse(chol), chol))
        before = self.poses.copy() if self.contact else None
        if means is None:
            self._k.propagate(self.poses, eps, mean, chol)
        else:
            self._k.propagate_each(self.poses, eps, means, chol)
        if self.contact:
            stopped = self._k.stop_at_walls(self.maps, self.grid.geometry, before, self.poses,
                                            float(self.contact.body_radius), int(self.contact.block_q), CONTACT_STEP)
            self.n_stopped += int(stopped)

    def update(self, ranges, beams=None, noise=None) -> float:
        """Weight with the scan, update the maps, resample when the ESS is low. Returns the normalised ESS.

        ranges: one reading per beam (metres, None/NaN for no echo, or SonarReadings); beams (and noise): this
        scan's beams if they differ from the constructor's (any count, scan to scan)."""
        return self._update(*self._scan(ranges, beams, noise))

    def _particle_means(self, mean, cov, turn, turn_sigma, t):
        """(N, 3): each particle's step mean through its own gait errors, then conditioned on the gyro turn as its
        own gyro errors read it (cov: the step's covariance before the turn, None without a turn); the states'
        walks first."""
        means = np.tile(mean, (self.n, 1))
        if self.gait is not None:
            dist = math.hypot(mean[0], mean[1])
            if dist > 0:
                g = self.gait
                if g.scale_walk > 0:
                    self.gait_scale += g.scale_walk * math.sqrt(dist) * self.rng.standard_normal(self.n)
                if g.side_walk > 0:
                    self.gait_side += g.side_walk * math.sqrt(dist) * self.rng.standard_normal(self.n)
            means[:, 0] *= 1.0 + self.gait_scale
            means[:, 1] = means[:, 1] * (1.0 + self.gait_scale) + self.gait_side * dist
        if turn is not None:
            read = np.full(self.n, turn)
            if self.gyro is not None:
                if t > 0 and self.gyro.rate_walk > 0:
                    self.gyro_rate += self.gyro.rate_walk * math.sqrt(t) * self.rng.standard_normal(self.n)
                read = (turn - self.gyro_rate * t) / (1.0 + self.gyro_scale)
            s = cov[2, 2] + turn_sigma * turn_sigma
            if s > 0:
                means += np.outer(read - means[:, 2], cov[:, 2] / s)
        return means

    def step(self, motion, scan, beams=None, noise=None, turn: float | None = None,
             turn_sigma: float | None = None, duration: float | None = None) -> float:
        """predict(motion, turn, turn_sigma, duration), then update(scan); the scan is checked first, and predict
        checks its own input before it moves a particle, so bad input changes nothing."""
        b, z = self._scan(scan, beams, noise)
        self.predict(motion, turn, turn_sigma, duration)
        return self._update(b, z)

    def _scan(self, ranges, beams, noise):
        if isinstance(beams, np.ndarray) and beams.ndim == 2 and beams.shape[1] == BEAM_COLS:
            b = beams  # already packed by beams.beam_array (a log's scans share one geometry)
        else:
            b = beam_array(beams, noise if noise is not None else self._noise) if beams is not None else self.beams
        if b is None:
            raise ValueError("no beams: pass beams= here or a calibration/beams to the constructor")
        return b, range_array(ranges, b.shape[0])

    def _update(self, b, z) -> float:
        self._fit_grid(b, z)
        pending, self._pending = self._pending, None
        mode = self.mode if self.n > 1 else MODE_MAP_ONLY
        method = self.proposal.method(b.shape[0])
        ends = scan_ends(b, z, self.grid.res) if method != "odometry" else None
        if method == "gmapping" and self.hits is None:
            if self.end_points == "tiles":
                self.hits = EndPoints(self.n, self.grid.height, self.grid.width)
            else:
                self.hits = zeros_aligned((self.n,) + self.grid.shape + (3,), np.int16)
        if pending is not None and method != "odometry":
            if method == "gmapping":
                self._gm_match(ends)  # poses hill-climbed from their motion samples, the likelihoods at the matches
            else:
                self._propose(pending, ends)  # poses and the scan's log-likelihoods from the matched proposal
            self._fit_grid(b, z)  # the matched poses' scans, which the maps take next
            self._k.scan_update(self.maps, self.grid.geometry, self.poses, b, z, self._arrays[MODE_MAP_ONLY],
                                np.zeros(self.n))
            if self.n == 1:
                mode = MODE_MAP_ONLY
        elif method == "gmapping":  # the first scan: the maps only (GMapping matches from the second on)
            self._k.scan_update(self.maps, self.grid.geometry, self.poses, b, z, self._arrays[MODE_MAP_ONLY],
                                np.zeros(self.n))
            mode = MODE_MAP_ONLY
        else:
            self._k.scan_update(self.maps, self.grid.geometry, self.poses, b, z, self._arrays[mode], self._loglik)
        if method == "gmapping":
            if isinstance(self.hits, EndPoints):
                self.hits.update(self.grid.geometry, self.poses, ends)
            else:
                (end_point_kernels if self.backend == "numba" else reference).hit_update(self.hits, self.grid.geometry,
                                                                                  self.poses, ends)
        if mode != MODE_MAP_ONLY:
            ll = self._loglik
            self.beta = self._temper(ll) if self.ess_floor is not None else 1.0
            if self.beta < 1.0:
                ll = ll * self.beta
            self.log_weights += ll
            self.log_score += ll
        self.log_weights -= self.log_weights.max()
        self.log_score -= self.log_score.max()
        w = self._k.normalise_log_weights(self.log_weights)
        self.neff = float(self._k.effective_sample_size(w))
        self._best = int(np.argmax(self.log_score if self.best_by == "lineage" else w))
        parent = np.arange(self.n)
        if self.neff < RESAMPLE_THRESHOLD:
            parent = self._resample(w)
        self._history.append(self.poses.copy())
        self._parents.append(parent)
        self.n_updates += 1
        return self.neff

    def _temper(self, ll) -> float:
        """The largest beta in (0, 1] whose weights, log_weights + beta * ll, keep the normalised ESS at or above
        ess_floor (bisection: the ESS falls as beta grows, from the weights' own ESS at beta 0)."""
        lw = self.log_weights

        def ess(beta):
            a = lw + beta * ll
            w = np.exp(a - a.max())
            return float(w.sum() ** 2 / (self.n * (w @ w)))

        if ess(1.0) >= self.ess_floor:
            return 1.0
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if ess(mid) >= self.ess_floor:
                lo = mid
            else:
                hi = mid
        return max(lo, 1e-6)

    def _gm_match(self, ends):
        """GMapping's loop (proposal.gm_match): every particle's motion sample (predict) is hill-climbed on its own
        map; self._loglik gets the likelihood at the match divided by ogain * N (GMapping's normalise)."""
        matched = np.zeros(self.n, dtype=np.int64)
        if self.backend == "numba":
            hits = self.hits.arrays if isinstance(self.hits, EndPoints) else self.hits
            proposal_kernels.gm_match(self.maps, hits, self.grid.geometry, self.poses, ends, self._settings,
                                      self._loglik, matched)
        else:
            reference.gm_match(self.maps, self.hits, self.grid.geometry, self.poses, ends, self._settings,
                               self._loglik, matched)
        self._loglik /= self.proposal.ogain * self.n
        self.n_matched += int(matched.sum())

    def _propose(self, pending, ends):
        """The scan-matching proposal (proposal.py) from the poses before the last predict: every particle's pose
        is redrawn around its scan match, self._loglik gets log eta (the proposal's normaliser)."""
        prior, motion = pending
        eps = self.rng.standard_normal((self.n, 3))
        matched = np.zeros(self.n, dtype=np.int64)
        k = proposal_kernels if self.backend == "numba" else reference
        k.scan_match(self.maps, self.grid.geometry, prior, ends, motion, eps, self._settings, self.poses,
                     self._loglik, matched)
        self.n_matched += int(matched.sum())

    def _fit_grid(self, b, z):
        """Grow a growing grid (GridSpec.grow) so that every particle's scan lies inside it: by whole tiles, at
        least GROW_MARGIN metres past the scan's extent on the side it left, every map copied into the larger grid."""
        g = self.grid
        if not g.grow or not len(b):
            return
        lo, hi = scan_extent(self.poses, b, z, self.model, g.res)
        step = TILE * g.res
        add = [max(0, math.ceil((g.x0 - lo[0]) / step)), max(0, math.ceil((g.y0 - lo[1]) / step)),
               max(0, math.ceil((hi[0] - (g.x0 + g.width * g.res)) / step)),
               max(0, math.ceil((hi[1] - (g.y0 + g.height * g.res)) / step))]
        if not any(add):
            return
        # past the reach by GROW_MARGIN, or by a quarter of the grid's side when that is more: a run that keeps
        # leaving its grid grows it a few times, not at every scan
        margin = math.ceil(max(GROW_MARGIN, GROW_SHARE * max(g.width, g.height) * g.res) / step)
        add = [a + margin if a else 0 for a in add]  # tiles added left, below, right, above
        th, tw = g.tiles  # whole tiles: an old partial tile's padding cells (never written) become unknown cells
        new = GridSpec(g.x0 - add[0] * step, g.y0 - add[1] * step, g.res, (th + add[1] + add[3]) * TILE,
                       (tw + add[0] + add[2]) * TILE, grow=True)
        if self.backend == "numba":
            maps = zeros_maps(self.n, new.height, new.width)
            kernels.grow_maps(self.maps, g.geometry, maps, new.geometry, add[1], add[0])
        else:
            maps = np.zeros((self.n,) + new.shape, dtype=np.int8)
            maps[:, add[1] * TILE:add[1] * TILE + g.height, add[0] * TILE:add[0] * TILE + g.width] = self.maps
        self.maps = maps
        if isinstance(self.hits, EndPoints):  # the tables move by whole tiles, the tiles stay
            self.hits.grow(new.height, new.width, add[1], add[0])
        elif self.hits is not None:
            hits = zeros_aligned((self.n,) + new.shape + (3,), np.int16)
            hits[:, add[1] * TILE:add[1] * TILE + g.height, add[0] * TILE:add[0] * TILE + g.width] = self.hits
            self.hits = hits
        self.grid = new
        self.n_grown += 1

    def _resample(self, w):
        idx = self._k.systematic_resample(w, float(self.rng.random()))
        parent, src, dst = self._k.plan_copies(idx)
        self._k.copy_maps(self.maps, src, dst)
        if isinstance(self.hits, EndPoints):  # the copies share their sources' tiles
            self.hits.share(src, dst)
        elif self.hits is not None:  # in place, row by row (a fancy-indexed copy would allocate them all first)
            self._k.copy_maps(self.hits.reshape(self.n, -1).view(np.int8), src, dst)
        self.poses[dst] = self.poses[src]
        self.log_score[dst] = self.log_score[src]
        for states in self._states():
            self._shrink_resample(states, w, src, dst)
        self.log_weights[:] = 0.0
        self.n_resamples += 1
        return parent

    def _states(self):
        """The per-particle motion-error states (FastSLAM's gyro and gait), each an (N,) array."""
        out = []
        if self.gyro is not None:
            out += [self.gyro_scale, self.gyro_rate]
        if self.gait is not None:
            out += [self.gait_scale, self.gait_side]
        return out

    def _shrink_resample(self, x, w, src, dst):
        """Resample one state array in place with Liu and West's kernel shrinkage (Liu & West, "Combined parameter
        and state estimation in simulation-based filtering", 2001): each copy is drawn around its parent shrunk
        towards the weighted mean, x' = a x + (1 - a) mean + h sd N(0, 1), a = sqrt(1 - h^2), so the cloud keeps
        the weighted mean and variance it had before resampling. A state that no scan has informed yet (a gyro
        scale while the crawler walks straight) then keeps its prior spread, instead of collapsing to one
        ancestor's value by the genealogy of the poses that resampling selects."""
        mean = float(w @ x)
        sd = math.sqrt(max(float(w @ (x - mean) ** 2), 0.0))
        x[dst] = x[src]
        h = STATE_SHRINK_H
        a = math.sqrt(1.0 - h * h)
        x[:] = a * x + (1.0 - a) * mean + h * sd * self.rng.standard_normal(self.n)

    # -- estimates ----------------------------------------------------------------------------------------------
    @property
    def weights(self) -> np.ndarray:
        return np.asarray(self._k.normalise_log_weights(self.log_weights))

    @property
    def best_index(self) -> int:
        """best_by "lineage": the particle whose ancestry has the highest total log-likelihood (GMapping's
        weightSum), which survives resampling, so the best particle does not jump with one scan's noise;
        "weight": the highest current weight (taken before resampling, whose survivors keep their slots)."""
        return self._best

    @property
    def best_pose(self) -> np.ndarray:
        return self.poses[self._best].copy()

    @property
    def best_path(self) -> np.ndarray:
        """(updates + 1, 3): the best particle's ancestry, the start prior, then its pose at every update."""
        k = self._best
        out = np.empty((len(self._history), 3))
        for t in range(len(self._history) - 1, -1, -1):
            out[t] = self._history[t][k]
            k = self._parents[t][k]
        return out

    @property
    def estimate(self) -> np.ndarray:
        """The filter's pose estimate, what the SDK reports (Controller, its routes and logs, the experiment's
        errors): the weighted mean pose (mean_pose). Measured against the best particle (best_pose) in the
        physical world on tuning seeds 10-29 of three scenes, its maximum error was lower in every scene at about
        the same final error (docs/slam.md, "Session 9"); the best particle's path (best_path) stays what the
        published map is rebuilt from, since it is one particle's consistent history."""
        return self.mean_pose

    @property
    def mean_pose(self) -> np.ndarray:
        """Weighted mean (x, y) and circular mean heading; (x, y) as offsets from the first particle, so a set of
        equal poses (the start) gives that pose exactly, not to the weights' rounding."""
        w = self.weights
        th = math.atan2(float(w @ np.sin(self.poses[:, 2])), float(w @ np.cos(self.poses[:, 2])))
        x0, y0 = self.poses[0, 0], self.poses[0, 1]
        return np.array([x0 + w @ (self.poses[:, 0] - x0), y0 + w @ (self.poses[:, 1] - y0), th])

    def log_odds(self, k: int) -> np.ndarray:
        """Particle k's map as an (H, W) int8 grid of log-odds steps (grid.LOG_ODDS_STEP each)."""
        if self.backend == "numba":
            return from_tiles(self.maps[k], self.grid.height, self.grid.width).copy()
        return self.maps[k].copy()

    def best_map(self) -> np.ndarray:
        """ML map of the best particle: -1 unknown, 0 free, 1 occupied (rows = y, cols = x)."""
        return ml_map(self.log_odds(self._best))

    def best_log_odds(self) -> np.ndarray:
        return self.log_odds(self._best)

    def mean_end_points(self) -> np.ndarray | None:
        """(N, H, W, 3) int16: every map's mean end points as plain grids (None before GMapping's first scan)."""
        if isinstance(self.hits, EndPoints):
            return self.hits.dense()
        return None if self.hits is None else self.hits.copy()

    @property
    def bytes_per_particle(self) -> int:
        """Map (and its mean end points, proposal "gmapping": a tile table and the share of the pool's tiles in use,
        each tile counted once however many particles point at it), pose, weight and per-step path (pose +
        parent) at the current length."""
        if isinstance(self.hits, EndPoints):
            hits = -(-self.hits.nbytes // self.n)
        else:
            hits = self.hits[0].nbytes if self.hits is not None else 0
        return self.grid.bytes_per_map + hits + 8 * 4 + len(self._history) * 32

    def world_to_cell(self, x, y):
        return self.grid.world_to_cell(x, y)

    def cell_to_world(self, row, col):
        return self.grid.cell_to_world(row, col)
