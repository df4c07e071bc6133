"""Grid-based FastSLAM (Rao-Blackwellised particle filter): a thin class owning plain arrays, the work in kernels."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..models import CONTACT_STEP, GYRO_TURN_SIGMA, wrap
from . import kernels, reference
from .beams import beam_array, range_array
from .grid import GridSpec, from_tiles, ml_map, q_to_probability, zeros_maps
from .sensor_model import LIKELIHOODS, MODE_MAP_ONLY, SensorModel

RESAMPLE_THRESHOLD = 0.5  # resample when the normalised ESS 1 / (N sum w^2) falls below this
BLOCK_Q = 20  # map-aware motion: cells at or above this (p = 0.73, a wall seen a few times) stop a body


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
        except (TypeError, ValueError):
            raise ValueError("motion must be a profile, a profile name or a (mean, cov) pair") from None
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


def cholesky_psd(cov):
    """Lower factor L with L L^T = cov; zero rows allowed (a noise-free component)."""
    w, v = np.linalg.eigh(cov)
    if w.min() < -1e-12 * max(1.0, abs(w.max())):
        raise ValueError("motion covariance must be positive semi-definite")
    try:
        return np.linalg.cholesky(cov + np.eye(3) * 1e-18)
    except np.linalg.LinAlgError:
        return v @ np.diag(np.sqrt(np.clip(w, 0.0, None)))


class FastSLAM:
    """N particles, each a pose, a log-weight and its own int8 log-odds map.

    calibration: an isas_crawler.models.Calibration (beams, sonar noise and motion profiles), or give beams=
    and noise= directly. Poses are in the map frame, whose origin is the given start pose's frame (the report's
    convention is start=(0, 0, 0)). unknown_heading: half-width (rad) of a uniform prior on the start heading.
    backend "numba" runs kernels.py, "reference" the slow reference.py (same results, for tests and benchmarks).
    best_by "lineage": the best particle has the highest total log-likelihood of its ancestry (GMapping's
    weightSum); "weight": the highest current weight.
    body_radius: the map-aware motion model (Probabilistic Robotics, sec. 5.5): each particle's body, a disc of
    this radius, stops where it would touch a cell of its own map with q >= block_q, as walls stop the real and
    the simulated crawler (sim.move_with_contact); None: the plain motion model.
    """

    def __init__(self, n_particles: int, calibration=None, *, beams=None, noise=None, grid: GridSpec | None = None,
                 size: float = 4.0, resolution: float = 0.02, start: Sequence[float] = (0.0, 0.0, 0.0),
                 seed=None, likelihood: str = "sonar", unknown_heading: float | None = None,
                 model: SensorModel | None = None, backend: str = "numba", best_by: str = "lineage",
                 body_radius: float | None = None, block_q: int = BLOCK_Q):
        if int(n_particles) < 1:
            raise ValueError(f"n_particles must be >= 1, got {n_particles}")
        if likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {sorted(LIKELIHOODS)}, got {likelihood!r}")
        if best_by not in ("lineage", "weight"):
            raise ValueError(f"best_by must be 'lineage' or 'weight', got {best_by!r}")
        self.best_by = best_by
        if backend not in ("numba", "reference"):
            raise ValueError(f"backend must be 'numba' or 'reference', got {backend!r}")
        self.n = int(n_particles)
        self.profiles = dict(getattr(calibration, "profiles", {}) or {})
        if beams is None and calibration is not None:
            beams = calibration.beams
        if noise is None and calibration is not None:
            noise = calibration.sonar_noise
        self._noise = noise
        self.beams = beam_array(beams, noise) if beams is not None else None
        self.model = model or SensorModel()
        self.params = self.model.vector()
        self.mode = LIKELIHOODS[likelihood]
        self.likelihood = likelihood
        start = np.asarray(start, dtype=np.float64).reshape(-1)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError("start must be a finite (x, y, theta)")
        self.grid = grid or GridSpec.around(start[0], start[1], size, resolution)
        self.rng = np.random.default_rng(seed)
        self._k = kernels if backend == "numba" else reference
        self.backend = backend
        self._prob = q_to_probability()
        self.poses = np.tile(start, (self.n, 1))
        if unknown_heading:
            if not 0 < unknown_heading <= math.pi:
                raise ValueError("unknown_heading must lie in (0, pi]")
            self.poses[:, 2] = reference.wrap_angle(start[2] + self.rng.uniform(-unknown_heading, unknown_heading,
                                                                               self.n))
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
        if body_radius is not None and not (math.isfinite(body_radius) and body_radius > 0):
            raise ValueError(f"body_radius must be > 0 metres (or None), got {body_radius!r}")
        if not 1 <= int(block_q) <= 127:
            raise ValueError(f"block_q must lie in [1, 127], got {block_q!r}")
        self.body_radius = None if body_radius is None else float(body_radius)
        self.block_q = int(block_q)
        self.n_stopped = 0  # particles the map-aware motion model stopped at a wall, over all steps
        self._factors = {}  # profile name -> (mean, Cholesky factor of its covariance)
        self._history = [self.poses.copy()]  # poses per step, after resampling
        self._parents = [np.arange(self.n)]  # slot of each particle's ancestor in the step before

    # -- filter steps -------------------------------------------------------------------------------------------
    def predict(self, motion, turn: float | None = None, turn_sigma: float = GYRO_TURN_SIGMA) -> None:
        """Sample every pose from the motion model (body-frame delta ~ N(mean, cov), translate then rotate).

        turn: the step's heading change as measured by a gyro (rad; SimCrawler.measured_turn), with standard
        deviation turn_sigma: the proposal then samples the step given that measurement (condition_on_turn). It
        says the same of every particle's step, so it leaves the weights alone."""
        if turn is not None:
            turn = float(turn)
            if not (math.isfinite(turn) and math.isfinite(turn_sigma) and turn_sigma >= 0):
                raise ValueError(f"turn must be finite and turn_sigma >= 0, got {turn!r}, {turn_sigma!r}")
            mean, cov = condition_on_turn(*motion_mean_cov(motion, self.profiles), turn, turn_sigma)
            chol = cholesky_psd(cov)
        elif isinstance(motion, str) and motion in self._factors:
            mean, chol = self._factors[motion]
        else:
            mean, cov = motion_mean_cov(motion, self.profiles)
            chol = cholesky_psd(cov)
            if isinstance(motion, str):  # a profile name: its factor is the same every step
                self._factors[motion] = (mean, chol)
        eps = self.rng.standard_normal((self.n, 3))
        before = self.poses.copy() if self.body_radius else None
        self._k.propagate(self.poses, eps, mean, chol)
        if self.body_radius:
            g = self.grid
            if self.backend == "numba":
                stopped = self._k.stop_at_walls(self.maps, g.height, g.width, g.tiles[1], before, self.poses,
                                                self.body_radius, self.block_q, CONTACT_STEP, g.x0, g.y0, g.res)
            else:
                stopped = self._k.stop_at_walls(self.maps, before, self.poses, self.body_radius, self.block_q,
                                                CONTACT_STEP, g.x0, g.y0, g.res)
            self.n_stopped += int(stopped)

    def update(self, ranges, beams=None, noise=None) -> float:
        """Weight with the scan, update the maps, resample when the ESS is low. Returns the normalised ESS.

        ranges: one reading per beam (metres, None/NaN for no echo, or SonarReadings); beams (and noise): this
        scan's beams if they differ from the constructor's (any count, scan to scan)."""
        return self._update(*self._scan(ranges, beams, noise))

    def step(self, motion, scan, beams=None, noise=None, turn: float | None = None,
             turn_sigma: float = GYRO_TURN_SIGMA) -> float:
        """predict(motion, turn, turn_sigma), then update(scan); the scan is checked first, and predict checks its
        own input before it moves a particle, so bad input changes nothing."""
        b, z = self._scan(scan, beams, noise)
        self.predict(motion, turn, turn_sigma)
        return self._update(b, z)

    def _scan(self, ranges, beams, noise):
        b = beam_array(beams, noise if noise is not None else self._noise) if beams is not None else self.beams
        if b is None:
            raise ValueError("no beams: pass beams= here or a calibration/beams to the constructor")
        return b, range_array(ranges, b.shape[0])

    def _update(self, b, z) -> float:
        g = self.grid
        mode = self.mode if self.n > 1 else MODE_MAP_ONLY
        if self.backend == "numba":
            self._k.scan_update(self.maps, g.height, g.width, g.tiles[1], self.poses, b, z, self.params, g.x0, g.y0,
                                g.res, mode, self._prob, self._loglik)
        else:
            self._k.scan_update(self.maps, self.poses, b, z, self.params, g.x0, g.y0, g.res, mode, self._prob,
                                self._loglik)
        if mode != MODE_MAP_ONLY:
            self.log_weights += self._loglik
            self.log_score += self._loglik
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

    def _resample(self, w):
        idx = self._k.systematic_resample(w, float(self.rng.random()))
        parent, src, dst = self._k.plan_copies(idx)
        self._k.copy_maps(self.maps, src, dst)
        self.poses[dst] = self.poses[src]
        self.log_score[dst] = self.log_score[src]
        self.log_weights[:] = 0.0
        self.n_resamples += 1
        return parent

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
    def mean_pose(self) -> np.ndarray:
        """Weighted mean (x, y) and circular mean heading."""
        w = self.weights
        th = math.atan2(float(w @ np.sin(self.poses[:, 2])), float(w @ np.cos(self.poses[:, 2])))
        return np.array([w @ self.poses[:, 0], w @ self.poses[:, 1], th])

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

    @property
    def bytes_per_particle(self) -> int:
        """Map, pose, weight and per-step path (pose + parent) at the current length."""
        return self.grid.bytes_per_map + 8 * 4 + len(self._history) * 32

    def world_to_cell(self, x, y):
        return self.grid.world_to_cell(x, y)

    def cell_to_world(self, row, col):
        return self.grid.cell_to_world(row, col)
