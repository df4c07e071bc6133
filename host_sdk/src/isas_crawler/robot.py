"""The robot API: one controller over a crawler that is real (a transport) or simulated (sim.SimCrawler).

    from isas_crawler import Crawler
    with Crawler.connect("http://arduino.local", password="arduino") as c:
        c.forward(); print(c.scan()[0].value)
"""
from __future__ import annotations

import time
from abc import ABC, abstractmethod
from pathlib import Path

from . import limits
from ._compat import renamed_keywords
from .errors import ArgumentError, CrawlerError, CrawlerTimeout, LinkError, NoEcho, ProtocolError, argument_error
from .gait import commanded_trace
from .calibration import Calibration, default_calibration
from .protocol import Command, command, parse_line
from .readings import DEFAULT_RULE, ImuReading, MoveResult, SonarReading, Status, reduce_readings
from .runlog import RunLog

SONAR_GAP_S = limits.SONAR_PING_GAP_MS / 1000  # the firmware spaces readings at least this far apart


class BaseCrawler(ABC):
    """Everything above the wire: argument checks, profiles, the queue, the outlier rule, the run log."""

    def __init__(self, calibration: Calibration | None = None, log=None, sonar_rule=DEFAULT_RULE, sonar_k=3.0,
                 retries=2, timeout=5.0, gait_time_factor=2.0):
        self.calibration = calibration or default_calibration()
        self._own_log = isinstance(log, (str, Path))
        self.log: RunLog | None = RunLog(log) if self._own_log else log
        reduce_readings(0, (), sonar_rule, sonar_k)  # validates rule and k now, not at the first scan
        self.sonar_rule, self.sonar_k = sonar_rule, sonar_k
        self.retries = int(retries)
        self.timeout = float(timeout)
        self.gait_time_factor = float(gait_time_factor)  # a MOVE's reply may take this × its commanded duration
        self._queue: list[tuple[str | tuple, int]] = []

    # ---- the wire ----------------------------------------------------------------------------------
    @abstractmethod
    def _exchange(self, cmd: Command, timeout: float) -> dict:
        """Send one command, return its decoded reply; raise a CrawlerError."""

    def _timeout_for(self, cmd: Command) -> float:
        if cmd.word == "MOVE":  # the reply comes when the gait is done
            trace = commanded_trace(cmd.args, calibration=self.calibration)
            return self.timeout + self.gait_time_factor * (trace[-1][0] - trace[0][0])
        if cmd.word == "US":
            return self.timeout + cmd.args[1] * SONAR_GAP_S
        return self.timeout

    def request(self, cmd: Command) -> dict:
        """Send cmd and return the reply. Reads are retried after link errors and timeouts; a command that moves
        the robot only when the error proves it did not run. Firmware rejections are never retried."""
        attempts = 1 + max(0, self.retries)
        for attempt in range(attempts):
            self._log("command", line=cmd.line, attempt=attempt)
            t0 = time.monotonic()
            try:
                reply = self._exchange(cmd, self._timeout_for(cmd))
            except CrawlerError as e:
                self._log("reply", line=cmd.line, error=_err_dict(e), elapsed_s=time.monotonic() - t0)
                transient = isinstance(e, (LinkError, CrawlerTimeout, ProtocolError))  # not auth, not the firmware
                if transient and attempt + 1 < attempts and (cmd.retry_safe or e.not_executed):
                    continue
                raise
            self._log("reply", line=cmd.line, reply=reply, elapsed_s=time.monotonic() - t0)
            return reply
        raise AssertionError("unreachable: the loop returns or raises")

    def call(self, line: str) -> dict:
        """Send one raw protocol line ("US,0,10" or "us/0/10"); it is checked as the firmware would first."""
        cmd = parse_line(line)
        if cmd is None:
            raise argument_error("empty_command", "an empty line")
        return self.request(cmd)

    def _log(self, type_, **fields):
        if self.log is not None:
            self.log.write(type_, **fields)

    # ---- measuring ---------------------------------------------------------------------------------
    @renamed_keywords(samples="readings")
    def sonar(self, sensor: int, readings: int = 10, rule: str | None = None, k: float | None = None,
              strict: bool = False) -> SonarReading:
        """`readings` pings of one sonar (0 front, 1 left, 2 back, 3 right) reduced by the outlier rule.
        strict: raise NoEcho when no reading had an echo (else reading.no_echo is True)."""
        cmd = command("US", sensor, readings)
        reply = self.request(cmd)
        raw = [None if mm is None else mm / 1000.0 for mm in reply["mm"]]
        reading = reduce_readings(sensor, raw, rule or self.sonar_rule, self.sonar_k if k is None else k)
        self._log("reading", **reading.to_dict())
        if strict and reading.no_echo:
            raise NoEcho(sensor, command=cmd)
        return reading

    @renamed_keywords(samples="readings")
    def scan(self, readings: int = 10, rule: str | None = None, k: float | None = None) -> list[SonarReading]:
        """All four sonars in sensor order (front, left, back, right), `readings` pings each."""
        scan = [self.sonar(s, readings, rule, k) for s in range(limits.SONAR_COUNT)]
        self._log("scan", ranges=[r.value for r in scan])
        return scan

    def imu(self) -> ImuReading:
        return ImuReading.from_reply(self.request(command("IMU")))

    def status(self) -> Status:
        return Status.from_reply(self.request(command("STATUS")))

    def stop(self) -> dict:
        """Halt a running gait (within one servo frame) and hold the pose."""
        return self.request(command("STOP"))

    def servo(self, index: int, us: int | None = None) -> int:
        """Read (or set, for calibration) one servo's pulse in µs."""
        args = (index,) if us is None else (index, us)
        return self.request(command("SERVO", *args))["us"]

    # ---- moving ------------------------------------------------------------------------------------
    @renamed_keywords(bigfoot="big_foot", front="front_foot", back="back_foot")
    def move(self, big_foot: int, front_foot: int, back_foot: int, min_height: int, max_height: int, count: int = 1,
             *, name: str | None = None) -> MoveResult:
        """One MOVE (the ranges are checked before sending: feet −100..100, heights 0..100, count 1..20)."""
        cmd = command("MOVE", big_foot, front_foot, back_foot, min_height, max_height, count)
        result = MoveResult.from_reply(self.request(cmd), name)
        per_step = self.calibration.profiles[name].move[5] if name else 1
        self._log("motion", name=name, move=list(cmd.args), done=result.done, steps=result.done // per_step,
                  stopped=result.stopped)
        self._after_move(result)
        return result

    def _after_move(self, result: MoveResult):
        """Hook for the simulated crawler (it logs its true pose)."""

    def walk(self, name: str, count: int = 1) -> MoveResult:
        """`count` steps of a named gait profile from the calibration file."""
        *feet_and_heights, movements = self._profile(name).move
        return self.move(*feet_and_heights, movements * int(count), name=name)

    def _profile(self, name):
        try:
            return self.calibration.profiles[name]
        except KeyError as e:
            raise ArgumentError(None, "unknown_profile",
                                f"no gait profile {name!r} (have {', '.join(self.calibration.profiles)})") from e

    def forward(self, count: int = 1) -> MoveResult:
        return self.walk("forward", count)

    def backward(self, count: int = 1) -> MoveResult:
        return self.walk("backward", count)

    def turn_left(self, count: int = 1) -> MoveResult:
        return self.walk("turn_left", count)

    def turn_right(self, count: int = 1) -> MoveResult:
        return self.walk("turn_right", count)

    def step_left(self, count: int = 1) -> MoveResult:
        return self.walk("step_left", count)

    def step_right(self, count: int = 1) -> MoveResult:
        return self.walk("step_right", count)

    # ---- the queue (the report's GUI queued key presses and ran them on space) ---------------------------
    def queue(self, motion, count: int = 1) -> list:
        """Queue a profile name or MOVE's six arguments (gait.MOVE_FIELDS); checked now, sent by execute()."""
        if isinstance(motion, str):
            self._profile(motion)
        else:
            command("MOVE", *motion)
            motion = tuple(motion)
        if not (isinstance(count, int) and count >= 1):
            raise argument_error("out_of_range", f"count must be a positive integer, got {count!r}")
        self._queue.append((motion, count))
        return self.queued

    @property
    def queued(self) -> list:
        return list(self._queue)

    def clear_queue(self):
        self._queue.clear()

    def execute(self, on_step=None) -> list[MoveResult]:
        """Run the queue in order. A failure or a STOP leaves that motion and the rest queued (nothing lost).
        on_step(motion, result) is called after each motion (e.g. to scan and update SLAM)."""
        results = []
        while self._queue:
            motion, count = self._queue[0]
            result = self.walk(motion, count) if isinstance(motion, str) else self.move(*motion[:5], motion[5] * count)
            if result.stopped or result.done < result.asked:
                break
            self._queue.pop(0)
            results.append(result)
            if on_step is not None:
                on_step(motion, result)
        return results

    # ---- lifetime ----------------------------------------------------------------------------------
    def close(self):
        if self._own_log and self.log is not None:
            self.log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _err_dict(e: CrawlerError) -> dict:
    return {"type": type(e).__name__, "code": getattr(e, "code", None), "name": getattr(e, "name", None),
            "message": str(e)}


class Crawler(BaseCrawler):
    """A crawler behind a transport (REST or serial); see Crawler.connect.

    settle_yaw (default on): a MOVE returns only once the firmware's sum of the z rate (IMU yaw_cdeg) has ended,
    IMU_YAW_SETTLE_MS of the robot's own clock (STATUS up_ms) past the MOVE's reply, so an `imu()` right after a
    move reads the move's whole turn, over the span GyroZero.correct takes off the offset for. (It was brought in
    when the firmware's ping loop did not run the sum's sampler and a scan sent at once froze the sum; the
    firmware now samples through a scan's ping gaps, tested with settle_yaw=False in tests/hil. Kept, measured
    in session 9 in the physical twin: an imu() at once after move() read 0.13-0.62° short of the whole sum on
    three of four motions, and 6.3° on one; with the wait, 0.000° on four, for ~0.35 s more a MOVE. The SDK's
    own order, MOVE then a scan then rest reads, reads the sum long after it ended either way: docs/twin.md.)"""

    def __init__(self, transport, settle_yaw=True, **kw):
        super().__init__(**kw)
        self.transport = transport
        self.settle_yaw = bool(settle_yaw)
        self._log("start", target=getattr(transport, "url", ""), transport=type(transport).__name__)

    def _after_move(self, result: MoveResult):
        if self.settle_yaw:
            self.wait_yaw_settled()

    def wait_yaw_settled(self) -> None:
        """Wait until the robot's clock is IMU_YAW_SETTLE_MS past now (a MOVE's reply comes at its gait's end, so
        its yaw sum has ended then), reading STATUS; a firmware whose clock does not move (or a STATUS that fails)
        ends the wait after the crawler's timeout, with a note in the run log."""
        deadline = time.monotonic() + self.timeout
        try:
            until = self.status().uptime + limits.IMU_YAW_SETTLE_MS / 1000.0
            while True:
                left = until - self.status().uptime
                if left <= 0:
                    return
                if time.monotonic() >= deadline:
                    break
                time.sleep(min(left, 0.05))  # the robot's clock may run slower or faster than ours (a twin)
        except CrawlerError as e:
            self._log("note", text=f"the yaw sum's settling not awaited: {e}")
            return
        self._log("note", text=f"the robot's clock did not reach the yaw sum's end within {self.timeout} s")

    @classmethod
    def connect(cls, url: str, password: str | None = None, timeout: float = 5.0, **kw):
        """Connect by URL: http://HOST[:PORT] (REST), serial:///dev/ttyACM0 or any pyserial URL, 'twin-url'
        (a running twin at $ISAS_TWIN_URL), or sim / sim://SCENE.json (a SimCrawler). timeout: seconds per reply (a MOVE gets
        its gait's duration on top)."""
        if url == "sim" or str(url).startswith("sim://"):
            from .sim import SimCrawler, default_scene_path, load_scene
            path = str(url)[len("sim://"):] or default_scene_path()
            return SimCrawler(load_scene(path), timeout=timeout, **kw)
        from .transport import open_transport
        return cls(open_transport(url, password=password, timeout=timeout), timeout=timeout, **kw)

    def _exchange(self, cmd: Command, timeout: float) -> dict:
        return self.transport.exchange(cmd, timeout)

    def close(self):
        try:
            self.transport.close()
        finally:
            super().close()
