"""Parameters of the inverse sonar model (map update) and of the range likelihood (particle weights).

Both are packed into one float vector for the kernels; the P_* constants name its slots.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .grid import Q_MAX, log_odds_to_q, q_to_probability

(P_Q_OCC, P_Q_FREE, P_Q_MAX, P_FREE_RANGE, P_NOECHO_FREE_RANGE, P_BAND_MIN, P_BAND_K, P_W_HIT, P_W_NEW,
 P_W_SHORT, P_W_RAND, P_P_NOECHO_OBSTACLE, P_P_NOECHO_CLEAR, P_LAMBDA_SHORT, P_CAP_K, P_TEMPER, P_OCC_WIDTH,
 P_CELL_VAR, P_Q_CONFIRMED, P_W_TENTATIVE, P_Q_GUARD, P_W_LONG, P_CARVE_TAN, P_CLEAR_RANGE, P_W_OBLIQUE,
 P_FACE_COS2, P_W_FACE, P_COUNT) = range(28)

# SensorModel.face_angle: a confirmed cell's wall direction is read off the confirmed cells within FACE_WINDOW cells
# of it (a (2 FACE_WINDOW + 1)^2 window); at least FACE_MIN_CELLS of them, lying along a line at least FACE_LINE
# straight (1: a line, 0: no direction; a corner or a blob is below it), or the cell counts as facing every way
FACE_WINDOW = 2
FACE_MIN_CELLS = 3
FACE_LINE = 0.5

MODE_SONAR, MODE_HEURISTIC, MODE_MAP_ONLY = 0, 1, 2
LIKELIHOODS = {"sonar": MODE_SONAR, "heuristic": MODE_HEURISTIC}


@dataclass(frozen=True)
class SensorModel:
    """Moravec-Elfes style inverse model over the cone plus a beam-mixture likelihood.

    Inverse model, per reading z (metres) of a beam with noise sigma(z):
      band half-width b = max(band_min, band_k * sigma(z));
      cells in the cone with r < min(z - b, free_range) get l_free; cells with |r - z| <= b get
      l_occ * min(1, max(occ_width, res) / arc width) (the echo came from one of the arc's cells, Moravec-Elfes'
      "somewhere occupied"), so a wide sonar arc at long range marks each cell weakly and free space carves it;
      a no-echo (or max-range) reading gives no occupied evidence, only l_free up to noecho_free_range.
    Likelihood p(z | map, pose), z* = range to the nearest occupied cell (q > 0) in the cone:
      p = w_hit N(z; z*, sigma_e) + w_new u N(0; 0, sigma_e) [z < z* - b]
          + w_short lambda e^(-lambda z) / (1 - e^(-lambda z*)) [z < z*] + w_rand / R,  sigma_e^2 = sigma(z)^2 + cell_var res^2, u = share of unknown cells in the band at z,
      no echo: p_noecho_obstacle if some occupied cell lies in the cone, else p_noecho_clear.
    Tentative cells: when the nearest occupied cell is below l_confirmed (one or two weak arc readings: a sonar
    arc's "somewhere occupied" leaves such cells beside every wall, and free space has not carved them yet), the
    echo came from it or, if it is an arc's artefact, from the nearest confirmed cell (q >= l_confirmed) beyond:
      p = w_tentative p(z | z*) + (1 - w_tentative) p(z | z*_confirmed).
    Without this, a tentative cell at a cone's edge makes a reading that passes it look impossible, and a turn
    that sweeps the cone edges over such cells pulls the heading several degrees with confidence. w_tentative = 1
    is the plain nearest-cell model. l_confirmed 0.4 and w_tentative 0.5 were chosen on held-out seeds 10-49
    and confirmed on 50-149 (docs/slam.md).
    cell_var: z* is a cell centre, while the wall it stands for lies somewhere in that cell. One cell's offset,
    uniform over a cell, has variance res^2 / 12; z* is the nearest of the few occupied cells the cone holds at
    that range, and the nearest of k uniform offsets has variance k / ((k + 1)^2 (k + 2)) res^2: 0.0375 for k = 3.
    0.04 was chosen on held-out seeds 50-149 among 0, 0.02, 0.04, 1/12 and the earlier 1/4 (docs/slam.md).
    temper (<= 1) flattens the log-likelihood because neighbouring readings are not independent.
    The physical world (issue 13; docs/slam.md, "Physical world"): a smooth wall at a steep incidence mirrors
    the beam away, so a sonar reading may be longer than the nearest wall in its cone (multipath: the echo of a
    wall behind it, by way of a bounce) or missing:
      guard: a reading that passes a cell of its cone at least l_guard sure (a wall seen a few times) before its
      band carves free space only up to that cell (less the band) and adds no occupied evidence (it may be a
      multipath echo from behind the wall); l_guard = 0 turns it off;
      w_long: a long echo, z > z* + b, has the likelihood w_long / (R - z*) (uniform beyond the wall) besides
      w_rand / R; p_noecho_obstacle: a cone with a wall in it may well give no echo;
      carve_cone: free space is carved only within this opening angle (rad) around the beam's axis, however
      wide the beam: an echo at z says the beam's strongest rays met no wall facing it before z, while a wall
      at a slant near the beam's edge returns nothing, so it is not free evidence there (the occupied band and
      the likelihood keep the whole cone); 0: the beam's own cone;
      clear_range: past free_range (and up to the band, and to a guarding wall), a reading still takes l_free
      off cells that hold occupied evidence, down to unknown, but marks no cell free: a long reading may have
      passed a mirror wall, so it cannot say that space is free, while an obstacle it went through (a
      multipath echo's band, an arc's artefact) it did not see; 0: off;
      w_oblique: the nearest wall cell z* may lie off the beam's axis, u = |across| / (along tan(half)) of the
      cone's half-width (0 on the axis, 1 at the edge); a flat wall whose nearest cell in the cone lies at its
      edge has its foot outside the cone, so the beam meets it at a steep incidence and a smooth wall mirrors it
      away. The hit term keeps g = 1 - w_oblique u^2 of w_hit, and the rest, (1 - g) w_hit, goes to the long
      echo beyond z* (uniform, as w_long): the HC-SR04's two-way pattern is -6 dB at the edge of the filter's
      30° cone, and a mirror beyond its critical angle returns nothing (acoustics.py); 0: off.
    Facing walls (MURIEL's idea, Konolige 1997: a sonar hears a surface it meets near face-on): face_angle > 0
      reads each confirmed cell's wall direction off the particle's own map (the principal axis of the confirmed
      cells in the FACE_WINDOW around it, when they lie along a line, FACE_LINE; a corner or a lone cell faces
      every way: a concave corner is a retro-reflector) and calls the cell facing when the ray from the sensor
      meets that wall within face_angle of its normal. z*_face is the nearest facing cell in the cone, and
      p = (1 - w_face) p(z | the cells above) + w_face p(z | z*_face): the echo came from the nearest wall, or
      from the nearest wall that faces the beam (a wall at a slant mirrors the beam away; smooth walls at 40 kHz
      have a critical angle of about 8°, rough ones about 35°, the filter does not know which). Without it, a
      wall mapped at a slant near the cone's edge makes a reading that passes it unlikely, and since the map
      behind a walking crawler is known and the map ahead of it is not, that edge sits mostly on the cone's
      trailing side: the particles turned away from it win, a steady heading pull (docs/slam.md, "Session 9").
      0: off, the default: on the physical world's tuning seeds it was not better everywhere (face_angle 20°,
      w_face 0.9: the table's maximum lower, the slanted wall's higher; 12-30° and w_face 1 worse).
    """

    l_occ: float = 0.85
    l_free: float = -0.40
    free_range: float = 1.0
    noecho_free_range: float = 0.0
    band_min: float = 0.01
    band_k: float = 1.0
    w_hit: float = 0.80
    w_new: float = 0.40
    w_short: float = 0.05
    w_rand: float = 0.05
    p_noecho_obstacle: float = 0.10
    p_noecho_clear: float = 0.90
    lambda_short: float = 1.0
    cap_k: float = 5.0
    temper: float = 0.5
    occ_width: float = 0.03
    cell_var: float = 0.04
    l_confirmed: float = 0.4
    w_tentative: float = 0.5
    l_guard: float = 0.4
    w_long: float = 0.1
    carve_cone: float = 0.0
    clear_range: float = 0.0
    w_oblique: float = 0.0
    face_angle: float = 0.0
    w_face: float = 0.5

    def __post_init__(self):
        if not (self.l_occ > 0 and self.l_free < 0):
            raise ValueError("l_occ must be > 0 and l_free < 0")
        for name in ("w_hit", "w_new", "w_short", "w_rand", "p_noecho_obstacle", "p_noecho_clear"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must lie in [0, 1]")
        if self.w_rand <= 0 or self.p_noecho_obstacle <= 0 or self.p_noecho_clear <= 0:
            raise ValueError("w_rand, p_noecho_obstacle, p_noecho_clear must be > 0 (no zero likelihoods)")
        if not 0 < self.temper <= 1:
            raise ValueError("temper must lie in (0, 1]")
        if self.occ_width <= 0:
            raise ValueError("occ_width must be > 0")
        if not 0 < self.w_tentative <= 1:
            raise ValueError("w_tentative must lie in (0, 1]")
        if self.l_guard < 0 or not 0 <= self.w_long <= 1:
            raise ValueError("l_guard must be >= 0 (0: off), w_long in [0, 1]")
        if not 0 <= self.w_oblique <= 1:
            raise ValueError("w_oblique must lie in [0, 1] (0: off)")
        if not 0 <= self.carve_cone < math.pi:
            raise ValueError("carve_cone must lie in [0, pi) rad (0: the beam's cone)")
        if not 0 <= self.face_angle <= 0.5 * math.pi or not 0 <= self.w_face <= 1:
            raise ValueError("face_angle must lie in [0, pi/2] rad (0: off), w_face in [0, 1]")
        if self.l_confirmed <= 0:
            raise ValueError("l_confirmed must be > 0")
        if self.cell_var < 0:
            raise ValueError("cell_var must be >= 0")
        if self.clear_range < 0:
            raise ValueError("clear_range must be >= 0 m (0: off)")
        if self.band_min <= 0 or self.free_range < 0 or self.noecho_free_range < 0 or self.lambda_short <= 0:
            raise ValueError("band_min, lambda_short must be > 0, free ranges >= 0")

    @classmethod
    def laser(cls, **fields) -> "SensorModel":
        """The model for a laser: its no-echo (max-range) reading says the beam crossed free space up to the beam's
        maximum range and met nothing, so it carves free space that far (a sonar's no echo, often a specular miss
        on a wall at a slant, carves only noecho_free_range) and is unlikely where the map holds a wall in the
        beam. A laser is not a sonar in a room of mirrors: its readings carve free space to the reading however
        long (free_range inf), and neither the multipath guard nor the long-echo term applies (l_guard 0,
        w_long 0: issue 13's sonar defaults), nor the facing walls (face_angle 0: a laser's spot is scattered back
        by any matt surface, whatever its slant). Other fields as given."""
        return cls(**{"noecho_free_range": math.inf, "p_noecho_obstacle": 0.02, "p_noecho_clear": 0.98,
                      "free_range": math.inf, "l_guard": 0.0, "w_long": 0.0, "face_angle": 0.0, **fields})

    def vector(self) -> np.ndarray:
        v = np.zeros(P_COUNT, dtype=np.float64)
        v[P_Q_OCC] = log_odds_to_q(self.l_occ)
        v[P_Q_FREE] = log_odds_to_q(self.l_free)
        v[P_Q_MAX] = Q_MAX
        v[P_FREE_RANGE] = self.free_range
        v[P_NOECHO_FREE_RANGE] = self.noecho_free_range
        v[P_BAND_MIN] = self.band_min
        v[P_BAND_K] = self.band_k
        v[P_W_HIT] = self.w_hit
        v[P_W_NEW] = self.w_new
        v[P_W_SHORT] = self.w_short
        v[P_W_RAND] = self.w_rand
        v[P_P_NOECHO_OBSTACLE] = self.p_noecho_obstacle
        v[P_P_NOECHO_CLEAR] = self.p_noecho_clear
        v[P_LAMBDA_SHORT] = self.lambda_short
        v[P_CAP_K] = self.cap_k
        v[P_TEMPER] = self.temper
        v[P_OCC_WIDTH] = self.occ_width
        v[P_CELL_VAR] = self.cell_var
        v[P_Q_CONFIRMED] = log_odds_to_q(self.l_confirmed)
        v[P_W_TENTATIVE] = self.w_tentative
        v[P_Q_GUARD] = log_odds_to_q(self.l_guard) if self.l_guard > 0 else 0
        v[P_W_LONG] = self.w_long
        v[P_CARVE_TAN] = math.tan(0.5 * self.carve_cone)
        v[P_CLEAR_RANGE] = self.clear_range
        v[P_W_OBLIQUE] = self.w_oblique
        v[P_FACE_COS2] = math.cos(2.0 * self.face_angle)
        v[P_W_FACE] = self.w_face if self.face_angle > 0 else 0.0  # 0: the facing search is skipped
        return v

    def arrays(self, mode: int = MODE_SONAR) -> ModelArrays:
        """The kernels' record of this model with likelihood `mode` (MODE_SONAR, MODE_HEURISTIC, MODE_MAP_ONLY)."""
        return ModelArrays(self.vector(), q_to_probability(), int(mode))


class ModelArrays(NamedTuple):
    """The sensor model as the kernels take it (SensorModel.arrays): the parameter vector (P_* slots), the table
    p(m_i) per int8 value (grid.q_to_probability, for the heuristic weight) and the likelihood mode (MODE_*)."""

    params: np.ndarray
    prob: np.ndarray
    mode: int


@dataclass(frozen=True)
class Sensor:
    """A range sensor as the filter sees it: its beams (objects with x, y, angle, cone, max_range[, min_range],
    body frame), their noise (one object with sigma0 and k, one per beam, or None when the beams carry their own),
    the SensorModel (inverse model and likelihood parameters) and the likelihood ("sonar" or "heuristic").
    beams and noise may be left None for FastSLAM to take them from its calibration."""

    beams: Sequence | None = None
    noise: object = None
    model: SensorModel = field(default_factory=SensorModel)
    likelihood: str = "sonar"

    def __post_init__(self):
        if self.likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {sorted(LIKELIHOODS)}, got {self.likelihood!r}")


__all__ = ["SensorModel", "Sensor", "ModelArrays", "MODE_SONAR", "MODE_HEURISTIC", "MODE_MAP_ONLY", "LIKELIHOODS"]
