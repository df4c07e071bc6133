"""The simulated world: scenes (walls as polylines), cone casting for the sonars, and SimCrawler.

SimCrawler answers the same protocol commands as the firmware (through the same codec), so everything above the
wire — the outlier rule, the queue, the run log — is the code that drives a real crawler.
"""
from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .calibration import Beam, Calibration
from .checkout import SCENES_DIR
from .errors import ArgumentError, argument_error
from .gait import commanded_trace, rest_us
from .acoustics import DEFAULT_MATERIAL, MATERIALS
from .jsonfile import read_json
from .kinematics import BODY_RADIUS, CONTACT_STEP, compose, gait_displacement
from .limits import IMU_YAW_SETTLE_MS
from .motion_model import GYRO_STREAM, GYRO_TURN_SIGMA, cov_sqrt
from .protocol import Command, decode_reply, error_reply, format_reply, parse_line
from .robot import BaseCrawler


def default_scene_path() -> Path:
    return SCENES_DIR / "table.json"


class SceneError(ValueError):
    """A scene file that does not follow the format (docs/demo.md, "Scene files"); the message names the spot."""


@dataclass
class Scene:
    """Walls as polylines (metres, world frame), the true start pose, and any keys the SDK does not know.

    materials: one acoustic material name per wall (acoustics.MATERIALS; None: the scene's `material`, whose
    default is acoustics.DEFAULT_MATERIAL); temperature_c: the air's temperature (None: the physics' default)."""
    name: str
    walls: list[np.ndarray]
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extra: dict = field(default_factory=dict)
    materials: list = field(default_factory=list)
    material: str = DEFAULT_MATERIAL
    temperature_c: float | None = None

    @property
    def segments(self) -> np.ndarray:
        """All wall segments as an (M, 2, 2) array."""
        segs = [np.stack([w[:-1], w[1:]], axis=1) for w in self.walls]
        return np.concatenate(segs) if segs else np.zeros((0, 2, 2))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of all walls."""
        pts = np.concatenate(self.walls) if self.walls else np.zeros((1, 2))
        return (*pts.min(axis=0), *pts.max(axis=0))

    def wall_material(self, i: int) -> str:
        return (self.materials[i] if i < len(self.materials) and self.materials[i] else None) or self.material

    def to_dict(self) -> dict:
        """The scene's JSON object: a wall with a material of its own is {"points": [...], "material": M}."""
        d = copy.deepcopy(self.extra)
        walls = []
        for i, w in enumerate(self.walls):
            m = self.materials[i] if i < len(self.materials) else None
            walls.append({"points": w.tolist(), "material": m} if m else w.tolist())
        d.update(name=self.name, walls=walls, start=list(self.start))
        if self.material != DEFAULT_MATERIAL:
            d["material"] = self.material
        if self.temperature_c is not None:
            d["temperature_c"] = self.temperature_c
        return d


def _number(v, where):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SceneError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def scene_from_dict(d, source="scene") -> Scene:
    """Validate a scene's JSON object; SceneError says what is wrong and where."""
    if not isinstance(d, dict):
        raise SceneError(f"{source}: expected a JSON object, got {type(d).__name__}")
    if "walls" not in d:
        raise SceneError(f"{source}: missing 'walls' (a list of polylines)")
    walls = d["walls"]
    if not isinstance(walls, list):
        raise SceneError(f"{source}: walls: expected a list of polylines")
    default = d.get("material", DEFAULT_MATERIAL)
    if default not in MATERIALS:
        raise SceneError(f"{source}: material: {default!r} is not one of {', '.join(MATERIALS)}")
    out, materials = [], []
    for i, w in enumerate(walls):
        mat = None
        if isinstance(w, dict):  # {"points": [[x, y], ...], "material": "smooth" | "rough"}
            mat = w.get("material")
            if mat is not None and mat not in MATERIALS:
                raise SceneError(f"{source}: walls[{i}].material: {mat!r} is not one of {', '.join(MATERIALS)}")
            unknown = set(w) - {"points", "material"}
            if unknown:
                raise SceneError(f"{source}: walls[{i}]: unknown key(s) {', '.join(sorted(unknown))}")
            w = w.get("points")
        materials.append(mat)
        if not isinstance(w, list) or len(w) < 2:
            raise SceneError(f"{source}: walls[{i}]: a polyline needs at least two [x, y] vertices")
        pts = []
        for j, p in enumerate(w):
            if not isinstance(p, list) or len(p) != 2:
                raise SceneError(f"{source}: walls[{i}][{j}]: expected [x, y], got {p!r}")
            pts.append([_number(p[0], f"{source}: walls[{i}][{j}][0]"), _number(p[1], f"{source}: walls[{i}][{j}][1]")])
        out.append(np.array(pts, dtype=float))
    start = d.get("start", [0.0, 0.0, 0.0])
    if not isinstance(start, list) or len(start) != 3:
        raise SceneError(f"{source}: start: expected [x, y, theta], got {start!r}")
    start = tuple(_number(v, f"{source}: start[{i}]") for i, v in enumerate(start))
    name = d.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise SceneError(f"{source}: name: expected a string, got {name!r}")
    temp = d.get("temperature_c")
    if temp is not None:
        temp = _number(temp, f"{source}: temperature_c")
        if not -40.0 <= temp <= 60.0:
            raise SceneError(f"{source}: temperature_c: {temp} °C is outside -40..60")
    extra = {k: copy.deepcopy(v) for k, v in d.items()
             if k not in ("name", "walls", "start", "material", "temperature_c")}
    return Scene(name, out, start, extra, materials if any(materials) else [], default, temp)


def load_scene(path) -> Scene:
    return scene_from_dict(read_json(path, SceneError), str(path))


def scene_json(scene: Scene) -> str:
    """The scene as JSON text, one polyline per line (diff-friendly)."""
    d = scene.to_dict()
    walls = ",\n  ".join(json.dumps(w, separators=(",", ":")) for w in d.pop("walls"))
    head = {k: d[k] for k in ("name", "start") if k in d}
    rest = {k: v for k, v in d.items() if k not in head}
    lines = [f" {json.dumps(k)}: {json.dumps(v)}" for k, v in {**head, **rest}.items()]
    return "{\n" + ",\n".join(lines + [f' "walls": [\n  {walls}\n ]']) + "\n}\n"


def save_scene(scene: Scene, path) -> Path:
    """Write a scene (unknown keys kept); atomic, so a failed write leaves the old file."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(scene_json(scene))
    tmp.replace(p)
    return p


def load_route(path) -> list[str]:
    """A route file ({"scene": ..., "motions": [profile names]}) as its list of motion names."""
    from .calibration import PROFILE_NAMES
    p = Path(path)
    d = read_json(p, SceneError)
    motions = d.get("motions") if isinstance(d, dict) else None
    if not isinstance(motions, list):
        raise SceneError(f"{p}: expected an object with a list 'motions'")
    for i, m in enumerate(motions):
        if m not in PROFILE_NAMES:
            raise SceneError(f"{p}: motions[{i}]: {m!r} is not one of {', '.join(PROFILE_NAMES)}")
    return motions


# ---- sonar geometry ------------------------------------------------------------------------------------

def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def beam_origin(pose, beam: Beam):
    """The sensor's world position and the beam's world direction."""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    return np.array([x + c * beam.x - s * beam.y, y + s * beam.x + c * beam.y]), th + beam.angle


def cast_cone(scene: Scene, pose, beam: Beam, segments: np.ndarray | None = None) -> float | None:
    """Distance from the sensor to the nearest wall point inside the beam's cone; None if none within max_range.

    Each segment is clipped to the wedge (two half-planes through the sensor, exact for cones under 180°), then
    the clipped part's point nearest the sensor is taken.
    """
    segs = scene.segments if segments is None else segments
    if len(segs) == 0:
        return None
    origin, a = beam_origin(pose, beam)
    h = beam.cone / 2
    d1 = np.array([math.cos(a - h), math.sin(a - h)])  # right edge
    d2 = np.array([math.cos(a + h), math.sin(a + h)])  # left edge
    A = segs[:, 0] - origin
    D = segs[:, 1] - segs[:, 0]
    t0 = np.zeros(len(segs))
    t1 = np.ones(len(segs))
    ok = np.ones(len(segs), dtype=bool)
    eps = 1e-12
    for c0, c1 in ((_cross(d1, A), _cross(d1, D)), (_cross(A, d2), _cross(D, d2))):  # c0 + t·c1 >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            root = -c0 / c1
        pos, neg = c1 > eps, c1 < -eps
        t0 = np.where(pos, np.maximum(t0, root), t0)
        t1 = np.where(neg, np.minimum(t1, root), t1)
        ok &= ~(~pos & ~neg & (c0 < -eps))
    ok &= t0 <= t1 + eps
    if not ok.any():
        return None
    dd = np.einsum("ij,ij->i", D, D)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dd > 0, -np.einsum("ij,ij->i", A, D) / dd, 0.0)
    t = np.clip(t, t0, np.maximum(t0, t1))
    dist = np.hypot(A[:, 0] + t * D[:, 0], A[:, 1] + t * D[:, 1])
    r = float(dist[ok].min())
    return r if r <= beam.max_range else None


def true_ranges(scene: Scene, pose, beams) -> list[float | None]:
    segs = scene.segments
    return [cast_cone(scene, pose, b, segs) for b in beams]


def clearance(segments: np.ndarray, points) -> np.ndarray:
    """Distance from each point (..., 2) to the nearest wall segment (inf without walls)."""
    p = np.asarray(points, dtype=float)[..., None, :]
    if len(segments) == 0:
        return np.full(p.shape[:-2], np.inf)
    a, d = segments[:, 0], segments[:, 1] - segments[:, 0]
    dd = np.einsum("ij,ij->i", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.where(dd > 0, np.einsum("...ij,ij->...i", p - a, d) / dd, 0.0), 0.0, 1.0)
    q = a + t[..., None] * d
    return np.hypot(*np.moveaxis(p - q, -1, 0)).min(axis=-1)


def move_with_contact(segments: np.ndarray, pose, delta, radius: float = BODY_RADIUS):
    """compose(pose, delta), but the body (a disc of `radius`) stops where it touches a wall.

    The translation is walked in CONTACT_STEP pieces and ends at the last piece that keeps the body clear, or, for
    a body already closer than `radius` (a start or a scene edited around it), that does not bring it closer
    still; the rotation happens in full (a disc turns freely). Returns (new pose, True if a wall stopped it)."""
    pose = np.asarray(pose, dtype=float)
    target = compose(pose, delta)
    if len(segments) == 0:
        return target, False
    p0, p1 = pose[:2], target[:2]
    n = max(1, int(math.ceil(float(np.hypot(*(p1 - p0))) / CONTACT_STEP)))
    path = p0 + np.linspace(0.0, 1.0, n + 1)[:, None] * (p1 - p0)
    gap = clearance(segments, path)
    blocked = (gap[1:] < radius) & (gap[1:] < gap[:-1])
    if not blocked.any():
        return target, False
    k = int(np.argmax(blocked))  # path[k] is the last clear point
    return np.array([path[k, 0], path[k, 1], target[2]]), True


# ---- the simulated crawler ---------------------------------------------------------------------------------

class SimCrawler(BaseCrawler):
    """A crawler in a scene: same API as Crawler, plus true_pose and true_path.

    physics (physics.Physics; default: everything on) is the world it walks in. MOVE: each movement's commanded
    servo trace goes through the gait kinematics (kinematics.gait_displacement); in the physical world the walking
    errors (walking.py: the surface's systematic bias, heavy-tailed noise shaped by the covariance of the
    profile with that MOVE (the nearest profile for other MOVEs), slips) make the true step, in the ideal world
    (Physics.ideal()) that covariance's Gaussian. US: in the physical world every ping is drawn from the HC-SR04
    acoustics (acoustics.py, physics.WorldSonar), in the ideal world the cone is cast from the true pose and each
    reading gets the calibration's sonar noise; readings are rounded to mm as the firmware reports them. The seed makes a run reproducible. The body is a disc of `body_radius`: a wall
    stops its translation at contact (move_with_contact), the rotation still happens; `contacts` counts the
    movements a wall stopped. `measured_turn` is the last MOVE's heading change as an integrated z gyro would
    measure it: in the physical world the part's (physics.Gyro: the run's zero-rate offset, which the IMU reply's z
    rate at rest shows with a sample's noise, the scale error, the samples' white noise as the firmware sums
    them); with no gyro physics (the ideal world, or the switch "gyro" off) the true turn plus independent noise
    of gyro_sigma (motion_model.GYRO_TURN_SIGMA, the figure the filter is told). Both are drawn from a random
    stream of their own, so reading the IMU or not leaves the true path of a seed as it was.
    """

    def __init__(self, scene: Scene, seed=None, calibration: Calibration | None = None,
                 body_radius: float = BODY_RADIUS, gyro_sigma: float = GYRO_TURN_SIGMA, physics=None,
                 gyro_session: int = 0, **kw):
        super().__init__(calibration=calibration, **kw)
        self.gyro_session = int(gyro_session)  # physics.Gyro's session: 0 a run, >= 1 another day of the part
        from .physics import Physics
        self.physics = Physics() if physics is None else physics
        if not (math.isfinite(gyro_sigma) and gyro_sigma >= 0):
            raise ValueError(f"gyro_sigma must be >= 0 rad, got {gyro_sigma!r}")
        self.body_radius = float(body_radius)
        self.gyro_sigma = float(gyro_sigma)
        self.measured_turn = 0.0  # rad: the last MOVE's heading change as the gyro saw it
        self._gyro_rng = np.random.default_rng([int(seed), GYRO_STREAM] if isinstance(seed, (int, np.integer))
                                               else None)
        self._turn = 0.0
        self.contacts = 0
        self.scene = scene
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._segments = scene.segments
        self._sonar = self._walker = None
        self._make_world()
        self._pose = np.array(scene.start, dtype=float)
        self._path = [self._pose.copy()]
        self._us = rest_us(self.calibration)
        self._t0 = time.monotonic()
        self._console = 0
        self.url = "sim"
        self._log("start", target="sim", scene=scene.to_dict(), seed=seed)
        self._log("pose", kind="true", pose=self._pose.tolist())

    def set_scene(self, scene: Scene):
        """Change the world around the crawler (the GUI's editor, calibration set-ups); the pose stays."""
        self.scene = scene
        self._segments = scene.segments
        if self._sonar is not None:
            from .acoustics import AcousticScene
            self._sonar.acoustic = AcousticScene.of(scene)
            self._sonar.temp_c = scene.temperature_c
            self._sonar._cache.clear()

    def _make_world(self):
        from .physics import Gyro, WorldSonar, make_walker
        p = self.physics
        self._sonar = WorldSonar(self.scene, p.sonar, self.seed) if p.sonar is not None else None
        self._walker = make_walker(self.scene, p.walking, self.seed) if p.walking is not None else None
        # the run's gyro: offset (ZRO) and scale (none in the ideal world)
        self.gyro = Gyro(p.gyro, self.seed, self.gyro_session)

    @property
    def gait_bias(self):
        """The walk's systematic error in this world (walking.GaitBias), None in the ideal world."""
        return None if self._walker is None else self._walker.bias

    @property
    def true_pose(self) -> np.ndarray:
        return self._pose.copy()

    @true_pose.setter
    def true_pose(self, pose):
        self._pose = np.array(pose, dtype=float).reshape(3)
        self._path.append(self._pose.copy())

    @property
    def true_path(self) -> np.ndarray:
        """(K, 3) true poses: the start, then one per movement."""
        return np.array(self._path)

    def true_ranges(self) -> list[float | None]:
        return true_ranges(self.scene, self._pose, self.calibration.beams)

    # ---- the simulated firmware ---------------------------------------------------------------------------
    def answer(self, line) -> str:
        """The reply the firmware's console would print for one request line ('' for an empty line)."""
        try:
            cmd = parse_line(line)
        except ArgumentError as e:
            return error_reply(e.name)
        return "" if cmd is None else self._reply(cmd)

    def _exchange(self, cmd: Command, timeout: float) -> dict:
        return decode_reply(self._reply(cmd), cmd)

    def _reply(self, cmd: Command) -> str:
        w, a = cmd.word, cmd.args
        if w == "US":
            return format_reply("US", a[0], self._readings_mm(a[0], a[1]))
        if w == "MOVE":
            return format_reply("MOVE", a[5], a[5], self._move(a))
        if w == "IMU":
            n = self._gyro_rng.normal  # the IMU's own stream: reading it leaves the world's draws alone
            ax, ay, az, gx, gy = n(0, 5), n(0, 5), 1000 + n(0, 5), n(0, 20), n(0, 20)
            # cdps: at rest, the z rate is the gyro's offset and a sample's noise (physics.Gyro)
            gz = (100 * math.degrees(self.gyro.read(self._gyro_rng)) if self.physics.gyro is not None
                  else n(0, 20))
            return format_reply("IMU", *(int(round(v)) for v in (ax, ay, az, gx, gy, gz, 2400 + n(0, 10),
                                                                 math.degrees(self.measured_turn) * 100)))
        if w == "STATUS":
            return format_reply("STATUS", {"fw": "sim", "up_ms": int((time.monotonic() - self._t0) * 1000),
                                           "reset": "power", "ram_free": 0, "gait": "idle",
                                           "servo_us": list(self._us),
                                           "link": {"up": True, "rx": 0, "tx": 0, "crc": 0, "retry": 0, "restart": 0},
                                           "err": 0})
        if w == "STOP":
            return format_reply("STOP", "idle")
        if w == "SERVO":
            if len(a) == 2:
                self._drive(commanded_servo(self._us, a[0], a[1], self.calibration), None)
            return format_reply("SERVO", a[0], self._us[a[0]])
        if w == "CONSOLE":
            if a:
                self._console = a[0]
            return format_reply("CONSOLE", self._console, 0)
        raise argument_error("unknown_command", w)

    def _readings_mm(self, sensor, n):
        beam = self.calibration.beams[sensor]
        if self._sonar is not None:  # the physical world: acoustics.py, in the firmware's whole millimetres
            return [None if v is None else int(round(v * 1000))
                    for v in self._sonar.readings(self._pose, beam, sensor, n)]
        r = cast_cone(self.scene, self._pose, beam, self._segments)
        if r is None:
            return [None] * n
        noisy = self.calibration.sonar_noise.sample(np.full(n, r), self.rng)
        return [None if v > beam.max_range else int(round(max(v, beam.min_range) * 1000)) for v in noisy]

    def _noise_cov(self, move):
        profiles = list(self.calibration.profiles.values())
        key = np.array(move[:5], dtype=float)
        best = min(profiles, key=lambda p: float(np.sum((np.array(p.move[:5], dtype=float) - key) ** 2)))
        return best.cov

    def _move(self, move) -> int:
        b, f, k, lo, hi, n = move
        cov = cov_sqrt(self._noise_cov(move))
        ms = 0.0
        self._turn = 0.0
        for _ in range(n):
            trace = _movement_trace((b, f, k, lo, hi), tuple(self._us), self.calibration)
            ms += self._drive(trace, cov)
        # the firmware sums the z rate over the gait and IMU_YAW_SETTLE_MS past it: the part's errors (physics.Gyro),
        # or the ideal gyro's independent noise
        self.measured_turn = self.gyro.measure(self._turn, ms / 1000.0 + IMU_YAW_SETTLE_MS / 1000.0, self._gyro_rng)
        if self.physics.gyro is None:
            self.measured_turn += float(self._gyro_rng.normal(0.0, self.gyro_sigma))
        return int(round(ms))

    def _drive(self, trace, noise_sqrt) -> float:
        """Move the true pose along a commanded trace (plus noise if given); returns its duration in ms."""
        delta = np.array(gait_displacement(trace, self.calibration))
        if noise_sqrt is not None and self._walker is not None:  # the physical world: walking.py
            delta = self._walker.movement(delta, noise_sqrt)
        elif noise_sqrt is not None:
            delta = delta + noise_sqrt @ self.rng.standard_normal(3)
        self._turn += float(delta[2])  # a wall stops the translation only: the body turns in full
        self._pose, hit = move_with_contact(self._segments, self._pose, delta, self.body_radius)
        if hit:
            self.contacts += 1
            self._log("note", text=f"a wall stopped the body at {self._pose[:2].round(4).tolist()}")
        self._path.append(self._pose.copy())
        self._us = list(trace[-1][1])
        return (trace[-1][0] - trace[0][0]) * 1000.0

    def _after_move(self, result):
        self._log("pose", kind="true", pose=self._pose.tolist())


@dataclass(frozen=True)
class _ServoSetup:
    """The part of a Calibration that commanded_trace reads; hashable, so traces can be cached by value."""
    servos: tuple
    timing: object


@lru_cache(maxsize=256)
def _movement_trace_cached(move5, start_us, setup: _ServoSetup):
    return tuple((t, tuple(us)) for t, us in commanded_trace((*move5, 1), start_us, setup))


def _movement_trace(move5, start_us, cal):
    """One movement's commanded trace; the same few MOVEs from the same few states recur all the time."""
    return _movement_trace_cached(tuple(move5), tuple(start_us), _ServoSetup(tuple(cal.servos), cal.timing))


def commanded_servo(us, index, target_us, cal):
    """The ramp the firmware makes for SERVO,index,target_us from pulses us."""
    speed = cal.timing.max_speed_us_per_frame
    cur = list(us)
    frames = [(0.0, list(cur))]
    t = 0.0
    while cur[index] != target_us:
        cur[index] += max(-speed, min(speed, target_us - cur[index]))
        t += cal.timing.frame_s
        frames.append((t, list(cur)))
    return frames
