"""A reader for CARMEN robot logs (the format of the Radish / Freiburg laser data sets), gzip or plain.

Records read (one per line, fields separated by white space; docs/datasets.md describes each):

  old format (CARMEN before 0.7, and most published logs):
    FLASER n r1 .. rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp
    RLASER   (the rear laser, the same fields)
    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
  new format (CARMEN 0.7 on):
    RAWLASER1..4 type start_angle fov resolution max_range accuracy remission_mode n r1 .. rn m e1 .. em
                 ipc_timestamp ipc_hostname logger_timestamp
    ROBOTLASER1..2 type start_angle fov resolution max_range accuracy remission_mode n r1 .. rn m e1 .. em
                 laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety side_safety
                 turn_axis ipc_timestamp ipc_hostname logger_timestamp
    PARAM name value [ipc_timestamp ipc_hostname logger_timestamp]   (robot_frontlaser_offset and
                 robot_rearlaser_offset give the old format's laser mountings)

Other records (SYNC, TRUEPOS, NMEA, GPS, ...) are skipped and counted; `#` starts a comment. A malformed line
raises CarmenError with the file, the line number and what was expected there.
"""
from __future__ import annotations

import gzip
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# The old format's FLASER / RLASER carry no geometry: a SICK LMS scanning 180 degrees from the robot's right,
# counter-clockwise. n readings over 180 degrees: 1 degree apart for 180 (the last at +89), 0.5 for 360; an odd
# count (181, 361) spans both ends (-90 to +90).
OLD_LASER_FOV = math.pi
OLD_LASER_START = -math.pi / 2
# The old format gives no maximum range either. A SICK LMS 2xx reports "no echo" as its largest value, 81.83 m in
# centimetre mode (8183); anything at or beyond it is no echo. A user may give another (read_carmen(max_range=)).
OLD_LASER_MAX_RANGE = 81.83


class LineError(ValueError):
    """A line of a dataset file that does not parse: the message names the file, the line and what was expected."""

    def __init__(self, path, line_no: int, message: str):
        super().__init__(f"{path}:{line_no}: {message}")
        self.path = str(path)
        self.line_no = line_no


class CarmenError(LineError):
    """A line of a CARMEN log that does not parse."""


@dataclass(frozen=True)
class LaserScan:
    """One laser scan: ranges (metres) at angles start + i * resolution in the laser's frame (counter-clockwise,
    0 ahead), the laser's mounting (x, y, theta) on the robot, the robot's odometry pose when the scan was taken,
    the sensor's maximum range (a reading at or beyond it is no echo) and the log's timestamp (ipc)."""

    kind: str  # the record: FLASER, RLASER, RAWLASER1.., ROBOTLASER1..
    timestamp: float
    ranges: np.ndarray
    start_angle: float
    resolution: float
    max_range: float
    odom: tuple[float, float, float] | None  # None for RAWLASER (no pose: interpolate from ODOM records)
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose: tuple[float, float, float] | None = None  # the log's own (possibly corrected) robot pose, when given
    remissions: np.ndarray | None = None
    line_no: int = 0

    @property
    def angles(self) -> np.ndarray:
        return self.start_angle + self.resolution * np.arange(len(self.ranges))


@dataclass(frozen=True)
class Odometry:
    timestamp: float
    pose: tuple[float, float, float]
    tv: float = 0.0
    rv: float = 0.0
    line_no: int = 0


@dataclass
class CarmenLog:
    """Everything read from one log, in file order: scans (every laser record), odometry (ODOM records), the
    PARAM values and how many lines of other records were skipped."""

    path: str
    scans: list[LaserScan] = field(default_factory=list)
    odometry: list[Odometry] = field(default_factory=list)
    params: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)

    def laser(self, kinds=("FLASER", "ROBOTLASER1", "RAWLASER1")) -> list[LaserScan]:
        """The scans of one laser: the first of `kinds` the log holds (the front laser, by default)."""
        for k in kinds:
            out = [s for s in self.scans if s.kind == k]
            if out:
                return out
        return []

    @property
    def duration(self) -> float:
        t = [s.timestamp for s in self.scans] + [o.timestamp for o in self.odometry]
        return max(t) - min(t) if t else 0.0


def open_text(path):
    """A text stream of a log file, gunzipped when it is gzip (by its magic bytes, whatever its name)."""
    path = Path(path)
    with open(path, "rb") as f:
        magic = f.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="ascii", errors="replace")
    return open(path, "rt", encoding="ascii", errors="replace")


def data_lines(path):
    """(line number, blank-separated fields) of each line of a log or relations file that holds more than a `#`
    comment or blanks (plain or gzip, as open_text)."""
    with open_text(path) as stream:
        for line_no, line in enumerate(stream, 1):
            text = line.split("#", 1)[0].strip()
            if text:
                yield line_no, text.split()


class _Fields:
    """The fields of one line, consumed left to right with the line's own error messages."""

    def __init__(self, path, line_no, parts):
        self.path, self.line_no, self.parts, self.k = path, line_no, parts, 1

    def fail(self, what):
        raise CarmenError(self.path, self.line_no, f"{self.parts[0]}: {what}")

    def _next(self, what):
        if self.k >= len(self.parts):
            self.fail(f"line ends after {len(self.parts)} fields, expected {what} (field {self.k + 1})")
        v = self.parts[self.k]
        self.k += 1
        return v

    def number(self, what) -> float:
        v = self._next(what)
        try:
            x = float(v)
        except ValueError:
            self.fail(f"expected {what} (a number) in field {self.k}, got {v!r}")
        if not math.isfinite(x):
            self.fail(f"expected {what} (a finite number) in field {self.k}, got {v!r}")
        return x

    def count(self, what) -> int:
        v = self._next(what)
        try:
            n = int(v)
        except ValueError:
            self.fail(f"expected {what} (a whole number) in field {self.k}, got {v!r}")
        if n < 0:
            self.fail(f"expected {what} >= 0 in field {self.k}, got {n}")
        return n

    def numbers(self, n, what) -> np.ndarray:
        if self.k + n > len(self.parts):
            self.fail(f"{what}: {n} values announced, the line holds {len(self.parts) - self.k} more fields")
        vals = self.parts[self.k:self.k + n]
        try:
            out = np.array(vals, dtype=np.float64)
        except ValueError:
            bad = next(i for i, v in enumerate(vals) if not _is_float(v))
            self.fail(f"{what}: value {bad + 1} (field {self.k + bad + 1}) is not a number: {vals[bad]!r}")
        if not np.all(np.isfinite(out)):
            bad = int(np.argmax(~np.isfinite(out)))
            self.fail(f"{what}: value {bad + 1} (field {self.k + bad + 1}) is not finite: {vals[bad]!r}")
        self.k += n
        return out

    def pose(self, what):
        return (self.number(f"{what} x"), self.number(f"{what} y"), self.number(f"{what} theta"))

    def stamps(self) -> float:
        """ipc_timestamp ipc_hostname logger_timestamp: the ipc time (the one relations refer to)."""
        t = self.number("ipc_timestamp")
        self._next("ipc_hostname")
        self.number("logger_timestamp")
        if self.k != len(self.parts):
            self.fail(f"{len(self.parts) - self.k} unexpected fields after logger_timestamp")
        return t


def _is_float(v):
    try:
        float(v)
        return True
    except ValueError:
        return False


def _old_laser(f: _Fields, kind, mount, max_range):
    n = f.count("the number of readings")
    if n == 0:
        f.fail("a scan with no readings")
    ranges = f.numbers(n, "ranges")
    pose = f.pose("pose")
    odom = f.pose("odometry")
    t = f.stamps()
    res = OLD_LASER_FOV / (n - 1 if n % 2 == 1 and n > 1 else n)
    return LaserScan(kind, t, ranges, OLD_LASER_START, res, max_range, odom, mount, pose, None, f.line_no)


def _new_laser(f: _Fields, kind):
    f.count("laser_type")
    start = f.number("start_angle")
    fov = f.number("field_of_view")
    res = f.number("angular_resolution")
    max_range = f.number("maximum_range")
    f.number("accuracy")
    f.number("remission_mode")
    n = f.count("the number of readings")
    ranges = f.numbers(n, "ranges")
    m = f.count("the number of remissions")
    rem = f.numbers(m, "remissions") if m else None
    if max_range <= 0:
        f.fail(f"maximum_range must be > 0, got {max_range}")
    if n > 1 and res == 0:
        res = fov / (n - 1)
    mount, pose, odom = (0.0, 0.0, 0.0), None, None
    if kind.startswith("ROBOTLASER"):
        laser = f.pose("laser pose")
        robot = f.pose("robot pose")
        for what in ("tv", "rv", "forward_safety_dist", "side_safety_dist", "turn_axis"):
            f.number(what)
        # the laser's pose relative to the robot's, from the two world poses the record gives
        c, s = math.cos(robot[2]), math.sin(robot[2])
        dx, dy = laser[0] - robot[0], laser[1] - robot[1]
        mount = (c * dx + s * dy, -s * dx + c * dy, _wrap(laser[2] - robot[2]))
        pose = odom = robot
    t = f.stamps()
    return LaserScan(kind, t, ranges, start, res, max_range, odom, mount, pose, rem, f.line_no)


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


OLD_LASERS = {"FLASER": "robot_frontlaser_offset", "RLASER": "robot_rearlaser_offset"}
NEW_LASERS = tuple(f"RAWLASER{i}" for i in range(1, 5)) + ("ROBOTLASER1", "ROBOTLASER2")


def read_carmen(path, max_range: float | None = None) -> CarmenLog:
    """Read a CARMEN log (plain or gzip). max_range: the old format's laser range limit (default
    OLD_LASER_MAX_RANGE, the SICK's no-echo value); the new format carries its own."""
    log = CarmenLog(str(path))
    old_max = OLD_LASER_MAX_RANGE if max_range is None else float(max_range)
    for line_no, parts in data_lines(path):
        tag = parts[0]
        f = _Fields(path, line_no, parts)
        if tag in OLD_LASERS:
            offset = _param_float(log, OLD_LASERS[tag], path, line_no)
            mount = (offset, 0.0, 0.0) if tag == "FLASER" else (-offset, 0.0, math.pi)
            log.scans.append(_old_laser(f, tag, mount, old_max))
        elif tag in NEW_LASERS:
            log.scans.append(_new_laser(f, tag))
        elif tag == "ODOM":
            pose = f.pose("odometry")
            tv, rv = f.number("tv"), f.number("rv")
            f.number("accel")
            log.odometry.append(Odometry(f.stamps(), pose, tv, rv, line_no))
        elif tag == "PARAM":
            if len(parts) < 3:
                f.fail("expected PARAM name value")
            log.params[parts[1]] = parts[2]
        elif tag[0].isalpha() and tag.replace("_", "").isalnum():
            log.skipped[tag] = log.skipped.get(tag, 0) + 1
        else:
            raise CarmenError(path, line_no, f"not a CARMEN record: {tag!r}")
    return log


def with_odometry(log: CarmenLog, scans=None) -> list[LaserScan]:
    """Scans with an odometry pose each: a scan without one (RAWLASER) gets the ODOM records' pose interpolated
    at its timestamp (linearly, the heading along the shorter arc); scans outside the ODOM records' time span, or
    in a log without any, are dropped."""
    scans = log.laser() if scans is None else scans
    if all(s.odom is not None for s in scans):
        return list(scans)
    if not log.odometry:
        return [s for s in scans if s.odom is not None]
    t = np.array([o.timestamp for o in log.odometry])
    p = np.array([o.pose for o in log.odometry])
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    out = []
    for s in scans:
        if s.odom is not None:
            out.append(s)
            continue
        if not t[0] <= s.timestamp <= t[-1]:
            continue
        k = int(np.clip(np.searchsorted(t, s.timestamp), 1, len(t) - 1)) if len(t) > 1 else 0
        if len(t) == 1:
            pose = tuple(p[0])
        else:
            a = (s.timestamp - t[k - 1]) / (t[k] - t[k - 1]) if t[k] > t[k - 1] else 0.0
            th = p[k - 1, 2] + a * _wrap(p[k, 2] - p[k - 1, 2])
            pose = (p[k - 1, 0] + a * (p[k, 0] - p[k - 1, 0]), p[k - 1, 1] + a * (p[k, 1] - p[k - 1, 1]), _wrap(th))
        out.append(LaserScan(s.kind, s.timestamp, s.ranges, s.start_angle, s.resolution, s.max_range,
                             tuple(float(v) for v in pose), s.mount, s.pose, s.remissions, s.line_no))
    return out


def _param_float(log, name, path, line_no) -> float:
    v = log.params.get(name, "0")
    try:
        return float(v)
    except ValueError:
        raise CarmenError(path, line_no, f"PARAM {name} must be a number, got {v!r}") from None
