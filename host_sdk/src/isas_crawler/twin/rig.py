"""The hil rig process (build/hil/crawler-rig) and a client for its control channel (docs/rig.md).

The rig runs with the control channel on its stdin/stdout: EOF on stdin ends it, so a twin that dies takes the
rig with it. A reader thread splits the rig's output into replies (one per request, in order) and `event` lines.
This is the one client of the rig: the twin, the rig's own tests (tools/hil/tests) and its smoke test and benchmark
use it. Standard library only. `Pty` reads and writes the firmware's Serial1 for those that talk to it directly.
"""

import collections
import logging
import os
import queue
import select
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("isas_crawler.twin.rig")

from ..checkout import FIRMWARE_ELF as DEFAULT_FIRMWARE, RIG_BINARY as DEFAULT_RIG
COMMAND_TIMEOUT_S = 5.0
FLASH_READ_MAX = 32768      # bytes per flash_read reply (the rig's limit: the whole flash)
ECHO_WORDS_PER_REQUEST = 24  # queued echoes per `echoes` request (a request line holds at most 255 characters)
FLASH_WRITE_CHUNK = 64      # bytes per flash_write request (a request line holds at most 255 characters)


class RigError(RuntimeError):
    """The rig is missing, would not start, died, or refused a request (reason from its `err` reply)."""

    def __init__(self, message, reason=None):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Reply:
    """One `ok` reply: its tokens after `ok`, those of the form key=value as a dict, and the line itself."""
    tokens: tuple
    values: dict
    line: str = ""

    @classmethod
    def parse(cls, line):
        tokens = tuple(line.split()[1:])
        return cls(tokens, dict(t.split("=", 1) for t in tokens if "=" in t), line)

    def int(self, key):
        return int(self.values[key], 0)

    def float(self, key):
        return float(self.values[key])


@dataclass(frozen=True)
class Pulse:
    """One decoded servo pulse: servo, rising edge (simulated µs), width and period (µs), flags."""
    servo: int
    t_us: int
    width_us: int
    period_us: int
    powered: bool
    limit: str          # "" within the calibrated limits, "L" below SERVOn_MIN_US, "H" above SERVOn_MAX_US

    @classmethod
    def parse(cls, text):
        ch, t_us, width, period, flags = text.split(",")
        return cls(int(ch), int(t_us), int(width), int(period), flags[:1] == "p", flags[1:])


@dataclass(frozen=True)
class Trace:
    pulses: tuple
    now_us: int
    next_us: int
    lost: bool


@dataclass(frozen=True)
class EchoWidth:
    """A queued echo given as the echo pulse's width in µs rather than a path length."""
    us: float


def _echo_word(echo):
    if echo is None:
        return "none"
    if isinstance(echo, EchoWidth):
        return f"{float(echo.us):.6g}us"
    return f"{float(echo):.6g}"


class Rig:
    """The rig process running `firmware` at `speed` (1 = wall clock, 0 = free-running)."""

    def __init__(self, firmware=None, binary=None, speed=1.0, seed=1, eeprom_hex=None, extra_args=(),
                 stderr_path=None):
        self.binary = Path(binary) if binary else DEFAULT_RIG
        self.firmware = Path(firmware) if firmware else DEFAULT_FIRMWARE
        self.speed = speed
        self.seed = seed
        self.eeprom_hex = eeprom_hex
        self.extra_args = tuple(extra_args)
        self.stderr_path = stderr_path
        self.pty = None
        self.ready = {}
        self.events = collections.deque(maxlen=1000)    # every event line after start-up, with the wall time
        self._replies = queue.Queue()
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._proc = None
        self._reader = None
        self._stderr = None
        self.returncode = None
        self._events_lock = threading.Lock()
        self._n_events = 0          # events ever appended (self.events keeps the last 1000)
        self._next_wait = 0         # index of the first event wait_event has not returned

    # --- process
    def start(self, timeout=10.0):
        for what, path, hint in (("rig", self.binary, "make -C tools/hil"),
                                 ("firmware ELF", self.firmware, "pio run -e yun_debian")):
            if not path.is_file():
                raise RigError(f"{what} {path} is missing; build it with `{hint}` (or `make test`)")
        cmd = [str(self.binary), "--speed", f"{self.speed:g}", "--seed", str(int(self.seed)), *self.extra_args]
        if self.eeprom_hex:
            cmd += ["--eeprom-hex", self.eeprom_hex]
        cmd.append(str(self.firmware))
        self._stderr = open(self.stderr_path, "ab") if self.stderr_path else subprocess.DEVNULL
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr,
                                      bufsize=0, start_new_session=True)
        self._reader = threading.Thread(target=self._read, name="twin-rig-reader", daemon=True)
        self._reader.start()
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.05):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                code = self._proc.poll()
                self.stop()
                what = f"exited with status {code}" if code is not None else f"did not report ready within {timeout} s"
                raise RigError(f"rig {what} at start-up ({' '.join(cmd)}); see {self.stderr_path or 'its stderr'}")
        return self

    def _read(self):
        for raw in self._proc.stdout:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("event "):
                kind, _, rest = line[6:].partition(" ")
                if kind == "pty":
                    self.pty = rest.strip()
                elif kind == "ready":
                    self.ready = Reply.parse("x " + rest).values
                    self._ready.set()
                else:
                    with self._events_lock:
                        self.events.append((time.monotonic(), kind, Reply.parse("x " + rest).values))
                        self._n_events += 1
                    if kind in ("crash", "reset"):
                        log.warning("rig event: %s", line)
            elif line:
                self._replies.put(line)
        self._replies.put(None)

    @property
    def running(self):
        return self._proc is not None and self._proc.poll() is None

    def __enter__(self):
        return self.start() if self._proc is None else self

    def __exit__(self, *exc):
        self.stop()

    def wait(self, timeout=5.0):
        """The rig's exit status once it has ended by itself (`quit`, a limit, a timeout); RigError if it runs on."""
        proc = self._proc
        if proc is None:
            return self.returncode
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise RigError(f"rig still running after {timeout} s") from None

    def hang_up(self, timeout=5.0):
        """Closes the rig's stdin as a parent that dies would; the rig ends: returns its exit status."""
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        return self.wait(timeout)

    def stop(self, timeout=3.0):
        """quit, then SIGTERM, then SIGKILL; leaves no process behind. Returns the exit status."""
        proc, self._proc = self._proc, None
        if proc is None:
            return self.returncode
        try:
            if proc.poll() is None:
                try:
                    proc.stdin.write(b"quit\n")
                    proc.stdin.close()
                except (OSError, ValueError):      # ValueError: stdin already closed (hang_up)
                    pass
                try:
                    proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGTERM)
                    try:
                        proc.wait(timeout)
                    except subprocess.TimeoutExpired:
                        os.killpg(proc.pid, signal.SIGKILL)
                        proc.wait(timeout)
        finally:
            if self._reader is not None:
                self._reader.join(timeout)
            for stream in (proc.stdin, proc.stdout):
                try:
                    stream.close()
                except OSError:
                    pass
            if self._stderr not in (None, subprocess.DEVNULL):
                self._stderr.close()
            self.returncode = proc.returncode
        return self.returncode

    # --- control channel
    def command(self, line, timeout=COMMAND_TIMEOUT_S):
        """Send one request; its Reply, or RigError for `err` replies, a dead rig or a timeout."""
        reply = self.request(line, timeout)
        if reply.startswith("ok"):
            return Reply.parse(reply)
        words = reply.split(maxsplit=2)
        reason = words[1] if len(words) > 1 else "unknown"
        raise RigError(f"rig refused {line!r}: {reply}", reason)

    def request(self, line, timeout=COMMAND_TIMEOUT_S):
        """Send one request; its reply line as it came (`ok …` or `err REASON …`). RigError: a dead rig, a timeout."""
        with self._lock:
            proc = self._proc
            if proc is None or proc.poll() is not None:
                raise RigError(f"rig is not running (request {line!r})")
            try:
                proc.stdin.write(line.encode("ascii") + b"\n")
            except (OSError, ValueError) as exc:
                raise RigError(f"rig control channel closed: {exc}") from exc
            try:
                reply = self._replies.get(timeout=timeout)
            except queue.Empty as e:
                raise RigError(f"rig did not answer {line!r} within {timeout} s") from e
        if reply is None:
            raise RigError(f"rig exited while answering {line!r}")
        return reply

    def time_us(self):
        return self.command("time").int("t_us")

    def speed_report(self):
        """{'target', 'ratio', 'total_ratio', 'sim_us', 'wall_us'} as floats."""
        return {k: float(v) for k, v in self.command("speed").values.items()}

    def set_speed(self, factor):
        self.command(f"speed {factor:g}")

    def lease(self, us=None):
        """Simulated time runs at most `us` past the last `servo trace` (the world's poll), 0: no lease; with no
        argument, the report {'lease_us', 'until_us', 'stalls', 'stalled_wall_us'} (rig.md)."""
        if us is None:
            return {k: int(v) for k, v in self.command("lease").values.items()}
        return self.command(f"lease {int(us)}").int("lease_us")

    def set_ranges(self, ranges_mm):
        """Four distances in mm (None: nothing in range)."""
        words = ["none" if r is None else str(int(round(r))) for r in ranges_mm]
        if len(words) != 4:
            raise ValueError("four ranges expected")
        self.command("ranges " + " ".join(words))

    def set_noise(self, sigma_mm, sensor="all"):
        self.command(f"noise {sensor} {float(sigma_mm):g}")

    def queue_echoes(self, sensor, echoes):
        """Queue what the next pings of `sensor` hear, one per ping, before the static range takes over again:
        each a path length in mm (float: timed in the rig's air, see set_sound_speed), None (no echo: a
        dropout) or EchoWidth(us) (the echo pulse's width itself). Returns how many are queued now; RigError
        (reason 'range') with nothing queued when they would not fit."""
        words = [_echo_word(e) for e in echoes]
        if len(words) > ECHO_WORDS_PER_REQUEST:           # several requests: all or nothing, as one would be
            state = self.echo_queue()
            if state["queued"][int(sensor)] + len(words) > state["max"]:
                raise RigError(f"echo queue of sensor {sensor} would overflow: {state['queued'][int(sensor)]} "
                               f"queued, {len(words)} more, {state['max']} at most", "range")
        queued = None
        for at in range(0, len(words), ECHO_WORDS_PER_REQUEST):
            chunk = " ".join(words[at:at + ECHO_WORDS_PER_REQUEST])
            queued = self.command(f"echoes {int(sensor)} {chunk}").int("queued")
        return queued if queued is not None else self.echo_queue()["queued"][int(sensor)]

    def clear_echoes(self, sensor="all"):
        self.command(f"echoes {sensor} clear")

    def echo_queue(self):
        """{'queued', 'used', 'fallback'}: per sensor, echoes waiting, pings served from the queue, pings that
        found it empty (the static range answered); and 'max', the queue's size."""
        values = self.command("echoes").values
        out = {k: [int(v) for v in values[k].split(",")] for k in ("queued", "used", "fallback")}
        out["max"] = int(values["max"])
        return out

    def set_sound_speed(self, mps):
        """The true speed of sound of the rig's air in m/s (its temperature); the firmware still assumes
        config.h's SONAR_SPEED_OF_SOUND_MM_S."""
        self.command(f"sound {float(mps):.6g}")

    def set_imu(self, ax, ay, az, gx, gy, gz, temp):
        self.command("imu " + " ".join(str(int(v)) for v in (ax, ay, az, gx, gy, gz, temp)))

    def imu_state(self):
        return self.command("imu").values

    def push_gyro(self, gz, duration_us, queue=False):
        """Play a z rate (raw LSB) for duration_us of simulated time from now, on top of what plays; queue: from
        the end of the last segment playing instead (rig.md)."""
        return self.command(f"gyro {int(gz)} {int(duration_us)}" + (" queue" if queue else "")).values

    def clear_gyro(self):
        self.command("gyro clear")

    def gyro_state(self):
        return self.command("gyro").values

    def gyro_errors(self, zro_mlsb=None, sigma_mlsb=None, seed=None):
        """The part's own z-rate errors on every sample (1/1000 LSB): zero-rate offset and white noise sigma per
        125 µs sample, the noise's seed (kept when None); with no arguments, the report (rig.md)."""
        if zro_mlsb is None:
            return self.command("gyro_errors").values
        tail = "" if seed is None else f" {int(seed)}"
        return self.command(f"gyro_errors {int(zro_mlsb)} {int(sigma_mlsb)}{tail}").values

    def fault(self, name, on=True):
        self.command(f"fault {name} {'on' if on else 'off'}")

    def faults(self):
        return {k: v == "on" for k, v in self.command("fault").values.items()}

    def servo_trace(self, since_us=None):
        """Trace of the pulses whose rising edge is later than since_us (all held, without it)."""
        reply = self.command("servo trace" if since_us is None else f"servo trace since {int(since_us)}")
        pulses = tuple(Pulse.parse(t) for t in reply.tokens if t.count(",") == 4)
        return Trace(pulses, reply.int("now"), reply.int("next"), reply.values.get("lost") == "1")

    def stack(self):
        return self.command("stack").values

    def stack_free(self):
        return self.command("stack").int("free")

    def uart(self):
        return self.command("uart").values

    def sonar(self):
        return self.command("sonar").values

    def mux(self):
        return self.command("mux").values

    def reset(self):
        """A power-on-like reset of the AVR (`event reset cause=command` follows)."""
        self.command("reset")

    # --- flash and the RESET line: what a bootloader session needs (docs/rig.md, "Flash")
    def flash_info(self):
        """{'app_bytes', 'flash_bytes', 'page_bytes', 'used', 'crc32', 'held'} as ints, 'image' as text."""
        values = self.command("flash").values
        return {k: (v if k == "image" else int(v, 0)) for k, v in values.items()}

    def flash_load(self, hex_path):
        """Programs an Intel HEX image, checked in full first (RigError reason 'image' or 'io', flash unchanged),
        then resets the AVR into it unless it is held in reset. Returns {'bytes', 'end', 'crc32', 'held'}."""
        path = str(Path(hex_path).resolve())
        if any(c.isspace() for c in path) or not path.isascii():
            raise RigError(f"the rig takes file names without spaces, in ASCII: {path!r}", "io")
        return {k: int(v, 0) for k, v in self.command(f"flash_load {path}", timeout=30.0).values.items()}

    def flash_read(self, address=0, length=None):
        """`length` bytes of flash from `address` (default: the whole application section)."""
        if length is None:
            length = self.flash_info()["app_bytes"] - address
        out = bytearray()
        while len(out) < length:
            n = min(FLASH_READ_MAX, length - len(out))
            out += bytes.fromhex(self.command(f"flash_read {address + len(out)} {n}").tokens[-1])
        return bytes(out)

    def flash_erase(self):
        """Erases the application section (to 0xFF); only while held in reset, as a bootloader has it."""
        self.command("flash_erase")

    def flash_write(self, address, data):
        """Programs `data` at `address` (clears bits only: erase first, as on the chip); only while held."""
        data = bytes(data)
        for at in range(0, len(data), FLASH_WRITE_CHUNK):
            self.command(f"flash_write {address + at} {data[at:at + FLASH_WRITE_CHUNK].hex()}")

    def hold(self):
        """Holds the AVR in reset (RESET low): the program stops, its pins let go, simulated time goes on."""
        self.command("hold")

    def release(self):
        """Lets RESET go: the program in flash starts (`event reset cause=external`, MCUSR EXTRF)."""
        self.command("release")

    def held(self):
        return self.command("cpu").values.get("held") == "1"

    def wait_event(self, kind, after=None, timeout=COMMAND_TIMEOUT_S, **match):
        """The next `kind` event (e.g. 'reset') after the one wait_event returned last, seen at or after the
        monotonic time `after` if given, whose values include `match` (e.g. cause='flash'): its values.
        RigError after `timeout` s."""
        deadline = time.monotonic() + timeout
        while True:
            with self._events_lock:
                events, first = list(self.events), self._n_events - len(self.events)
            for i, (seen, what, values) in enumerate(events, start=first):
                if i >= self._next_wait and what == kind and (after is None or seen >= after) and \
                        all(values.get(k) == str(v) for k, v in match.items()):
                    self._next_wait = i + 1
                    return values
            if time.monotonic() > deadline or (self._proc is not None and self._proc.poll() is not None
                                               and not self._reader.is_alive()):
                raise RigError(f"no '{kind}' event {match or ''} within {timeout} s")
            time.sleep(0.005)

    def resets(self, cause=None):
        """Reset events seen so far (optionally only those with `cause`)."""
        return [e for e in list(self.events) if e[1] == "reset" and (cause is None or e[2].get("cause") == cause)]

    def crashes(self):
        return [e for e in list(self.events) if e[1] == "crash"]


class Pty:
    """The firmware's Serial1 as the rig's pty offers it: raw bytes both ways, reads with a timeout."""

    def __init__(self, path):
        self.path = path
        self._fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._buf = b""

    def write(self, data):
        os.write(self._fd, data)

    def read(self, n_or_until, timeout=10.0):
        """Exactly n bytes (an int), or up to and including a delimiter (bytes); RigError after `timeout` s.
        Never reads past what it returns, so another reader (a Bridge daemon) can take the fd over after it."""
        deadline = time.monotonic() + timeout
        while True:
            if isinstance(n_or_until, int) and len(self._buf) >= n_or_until:
                out, self._buf = self._buf[:n_or_until], self._buf[n_or_until:]
                return out
            if isinstance(n_or_until, bytes) and n_or_until in self._buf:
                k = self._buf.index(n_or_until) + len(n_or_until)
                out, self._buf = self._buf[:k], self._buf[k:]
                return out
            left = deadline - time.monotonic()
            if left <= 0:
                raise RigError(f"pty: {n_or_until!r} not seen within {timeout} s (have {self._buf[-200:]!r})")
            ready, _, _ = select.select([self._fd], [], [], min(left, 0.2))
            if ready:
                self._take(n_or_until)

    def _take(self, n_or_until):
        try:
            if isinstance(n_or_until, int):
                self._buf += os.read(self._fd, n_or_until - len(self._buf))
                return
            while not self._buf.endswith(n_or_until):       # a byte at a time: nothing past the delimiter
                byte = os.read(self._fd, 1)
                if not byte:
                    return
                self._buf += byte
        except BlockingIOError:
            pass

    def fileno(self):
        return self._fd

    def line(self, timeout=10.0):
        """The next line, without its LF, as text."""
        return self.read(b"\n", timeout)[:-1].decode(errors="replace")

    def close(self):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
