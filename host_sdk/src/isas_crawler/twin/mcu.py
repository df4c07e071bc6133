"""The twin's side of the Yún's ATmega tools: a Unix socket in the sandbox root that yuntools.py talks to.

One request line per connection (`flash PATH`, `merge PATH`, `kill-bridge`, `reset`), answered with `out TEXT` /
`err TEXT` lines and a final `exit N`. The handlers are the Twin's (runner.py): they check and write the rig's
flash, reset the AVR and stop the Bridge daemon, as the Yún's scripts do over its SPI and reset lines.
"""

import logging
import os
import socket

from .service import ServiceThread

log = logging.getLogger("isas_crawler.twin.mcu")

MAX_REQUEST = 4096


class Output:
    """What a handler prints: out(text) to the tool's stdout, err(text) to its stderr."""

    def __init__(self, conn):
        self.conn = conn
        self.lines = []

    def _send(self, kind, text):
        for line in str(text).splitlines() or [""]:
            self.lines.append((kind, line))
            try:
                self.conn.sendall(f"{kind} {line}\n".encode("utf-8"))
            except OSError:
                pass                      # the tool went away; the work goes on to a consistent end

    def out(self, text):
        self._send("out", text)

    def err(self, text):
        self._send("err", text)


class McuService(ServiceThread):
    """Serves `handlers` {verb: fn(argument, Output) -> exit status} on a Unix socket, one client at a time."""

    def __init__(self, path, handlers):
        super().__init__("twin-mcu")
        self.path = str(path)
        self.handlers = dict(handlers)
        self.requests = []               # (verb, argument, exit status) of every request served
        self._sock = None

    def start(self):
        if os.path.exists(self.path):
            os.unlink(self.path)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(self.path)
        os.chmod(self.path, 0o666)       # NOTE: the login's user namespace maps an unprivileged uid to its root
        self._sock.listen(4)
        self._sock.settimeout(0.1)
        self.start_thread()
        return self

    def stop(self):
        self.stop_thread()
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        try:
            os.unlink(self.path)
        except OSError:
            pass

    def _run(self):
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            with conn:
                self._serve(conn)

    def _serve(self, conn):
        conn.settimeout(5.0)
        data = b""
        try:
            while b"\n" not in data and len(data) < MAX_REQUEST:
                chunk = conn.recv(1024)
                if not chunk:
                    return
                data += chunk
        except OSError:
            return
        conn.settimeout(None)
        verb, _, argument = data.split(b"\n", 1)[0].decode("utf-8", "replace").strip().partition(" ")
        out = Output(conn)
        handler = self.handlers.get(verb)
        if handler is None:
            out.err(f"unknown request {verb!r}")
            status = 1
        else:
            try:
                status = int(handler(argument, out))
            except Exception as exc:     # NOTE: a handler's bug is the tool's error, never the twin's death
                log.exception("mcu request %r failed", verb)
                out.err(f"{verb}: internal error: {exc}")
                status = 1
        self.requests.append((verb, argument, status))
        try:
            conn.sendall(f"exit {status}\n".encode())
        except OSError:
            pass
