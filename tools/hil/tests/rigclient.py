"""rigclient: start build/hil/crawler-rig and talk to it (control channel of docs/rig.md, plus its pty).

Standard library only, so the rig's own tests run without the venv; the twin's Python side may reuse it.
Every wait has a timeout; close() always leaves no process behind.
"""
import os
import select
import subprocess
import time


class RigError(RuntimeError):
    """The rig answered `err …`, exited, or did not answer in time."""


class Rig:
    def __init__(self, rig, elf, *args, timeout=30.0, stderr_path=None):
        """Start the rig on `elf` with extra command-line `args`; `timeout` is the rig's own wall limit."""
        self.events = []
        self._err = open(stderr_path or os.devnull, "w")
        self.proc = subprocess.Popen(
            [rig, "--timeout", str(timeout), *args, elf],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._err)
        self._out = b""
        self._pty_buf = b""
        self.pty_fd = None
        try:
            first = self._line(10.0)
            if not first.startswith("event pty "):
                raise RigError("rig did not start: %r" % first)
            self.pty_path = first.split()[2]
            self.ready = self._line(10.0)
            if not self.ready.startswith("event ready "):
                raise RigError("no ready event: %r" % self.ready)
            self.pty_fd = os.open(self.pty_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except Exception:
            self.close()
            raise

    # ---- control channel ----
    def _line(self, timeout):
        end = time.monotonic() + timeout
        while b"\n" not in self._out:
            left = end - time.monotonic()
            if left <= 0:
                raise RigError("no line from the rig within %.1f s" % timeout)
            r, _, _ = select.select([self.proc.stdout], [], [], left)
            if r:
                chunk = os.read(self.proc.stdout.fileno(), 1 << 20)
                if not chunk:
                    raise RigError("rig closed its stdout (exit %s)" % self.proc.poll())
                self._out += chunk
        line, self._out = self._out.split(b"\n", 1)
        return line.decode()

    def send(self, line):
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()

    def reply(self, timeout=10.0):
        """Next reply line; event lines on the way are kept in self.events."""
        while True:
            line = self._line(timeout)
            if line.startswith("event "):
                self.events.append(line)
                continue
            return line

    def cmd(self, line, timeout=10.0):
        """Send one request, return its `ok …` reply; raise RigError on `err …`."""
        self.send(line)
        r = self.reply(timeout)
        if not r.startswith("ok"):
            raise RigError("%s -> %s" % (line, r))
        return r

    def raw(self, line, timeout=10.0):
        self.send(line)
        return self.reply(timeout)

    def wait_event(self, prefix, timeout=10.0):
        end = time.monotonic() + timeout
        while True:
            for i, e in enumerate(self.events):
                if e.startswith("event " + prefix):
                    return self.events.pop(i)
            left = end - time.monotonic()
            if left <= 0:
                raise RigError("no 'event %s' within %.1f s" % (prefix, timeout))
            line = self._line(left)
            if line.startswith("event "):
                self.events.append(line)
            else:
                raise RigError("unexpected reply while waiting for an event: %r" % line)

    @staticmethod
    def fields(reply):
        """`ok a=1 b=x` -> {'a': '1', 'b': 'x'}."""
        return dict(t.split("=", 1) for t in reply.split() if "=" in t)

    # ---- pty (the firmware's Serial1) ----
    def write_pty(self, data):
        os.write(self.pty_fd, data)

    def read_pty(self, n_or_until, timeout=10.0):
        """Bytes from the pty: exactly n bytes (int) or up to and including a delimiter (bytes)."""
        end = time.monotonic() + timeout
        while True:
            if isinstance(n_or_until, int) and len(self._pty_buf) >= n_or_until:
                out, self._pty_buf = self._pty_buf[:n_or_until], self._pty_buf[n_or_until:]
                return out
            if isinstance(n_or_until, bytes) and n_or_until in self._pty_buf:
                k = self._pty_buf.index(n_or_until) + len(n_or_until)
                out, self._pty_buf = self._pty_buf[:k], self._pty_buf[k:]
                return out
            left = end - time.monotonic()
            if left <= 0:
                raise RigError("pty: %r not seen within %.1f s (have %r)" % (n_or_until, timeout, self._pty_buf[-200:]))
            r, _, _ = select.select([self.pty_fd], [], [], min(left, 0.2))
            if r:
                try:
                    self._pty_buf += os.read(self.pty_fd, 65536)
                except BlockingIOError:
                    pass

    def pty_line(self, timeout=10.0):
        return self.read_pty(b"\n", timeout)[:-1].decode(errors="replace")

    def ask(self, c, timeout=10.0):
        """One-letter command to a test program on the pty, its one-line answer."""
        self.write_pty(c.encode())
        return self.pty_line(timeout)

    # ---- end ----
    def close(self):
        if self.pty_fd is not None:
            os.close(self.pty_fd)
            self.pty_fd = None
        if self.proc.poll() is None:
            try:
                self.send("quit")
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self.proc.kill()
                self.proc.wait(5)
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        self._err.close()
        return self.proc.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
