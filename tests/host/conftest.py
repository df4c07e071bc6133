"""Fixtures for the SDK's transport tests: a real HTTP server playing the Yún's REST rules, and a real pty playing
the firmware's console. Behind both, SimCrawler.answer gives the firmware's replies (the twin replaces this later)."""
import base64
import hashlib
import os
import select
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import unquote, urlsplit

import pytest

from isas_crawler._errors import ERRORS
from isas_crawler.protocol import error_reply
from isas_crawler.sim import SimCrawler, default_scene_path, load_scene

HTTP_OF = {name: http for _c, (name, http, *_r) in ERRORS.items()}


def new_sketch(seed=0):
    return SimCrawler(load_scene(default_scene_path()), seed=seed)


def sketch_output(reply: str, keepalive_spaces=0) -> bytes:
    """What the sketch writes to the REST client: a CGI header block, keep-alive spaces, then the object."""
    import json
    obj = json.loads(reply)
    status = HTTP_OF.get(obj.get("name"), 200) if next(iter(obj)) == "err" else 200
    return (f"Status: {status}\r\nContent-Type: application/json\r\n\r\n" + " " * keepalive_spaces + reply).encode()


def yun_reply(out: bytes):
    """How the Linux side turns the sketch's output into HTTP (bridge-protocol.md §4): status, headers, body."""
    lines = out.split(b"\r\n")
    if len(lines) == 1 or not lines[0].startswith(b"Status"):
        return 200, {"Content-Type": "text/plain"}, out
    headers, status = {}, 200
    for i, line in enumerate(lines):
        if line == b"":
            return status, headers, b"\r\n".join(lines[i + 1:])
        key, _, value = line.decode().partition(":")
        if key == "Status":
            status = int(value.split()[0])
        else:
            headers[key] = value.strip()
    return 500, {}, b""


class YunRest:
    """A real HTTP server on 127.0.0.1 with the Yún's REST rules in front of a simulated sketch."""

    def __init__(self, password=None, socket_timeout=0.5):
        self.sketch = new_sketch()
        self.password = password
        self.socket_timeout = socket_timeout
        self.sketch_up = True
        self.stall = set()        # command words the sketch never finishes (the Linux side answers 500)
        self.move_s = 0.0         # how long a MOVE takes; the sketch sends a space every keepalive_s meanwhile
        self.keepalive_s = 0.1
        self.fail_first = 0       # this many requests are dropped before any reply (connection reset)
        self.force = {}           # command word -> error name the sketch answers instead (hardware faults, busy)
        self.raw_output = None    # bytes the sketch writes instead of a reply (no header block: 200 text/plain)
        self.lines = []           # what reached the sketch
        self.auth_seen = []
        self.clients_gone = 0
        self._lock = threading.Lock()  # one request at a time reaches the sketch (backlog 1)
        yun = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                yun._handle(self)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    @property
    def url(self):
        return f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def _authorised(self, h):
        if self.password is None:
            return True
        auth = h.headers.get("Authorization")
        self.auth_seen.append(auth)
        if not auth:
            self._send(h, 401, {"WWW-Authenticate": 'Basic realm="arduino"'}, b"")
            return False
        user, _, pw = base64.b64decode(auth.split()[1]).decode().partition(":")
        sha = hashlib.sha256(self.password.encode()).hexdigest()
        if user != "root" or pw not in (self.password, sha):
            self._send(h, 403, {}, b"")
            return False
        return True

    def _send(self, h, status, headers, body):
        try:
            h.send_response(status)
            for k, v in headers.items():
                h.send_header(k, v)
            h.send_header("Content-Length", str(len(body)))
            h.end_headers()
            h.wfile.write(body)
        except (BrokenPipeError, ConnectionResetError):
            self.clients_gone += 1  # the client gave up first (its timeout): the Yún drops the reply too

    def _handle(self, h):
        path = urlsplit(h.path).path
        if not path.startswith("/arduino"):
            return self._send(h, 404, {}, b"not found")
        if not self._authorised(h):
            return
        segments = [unquote(s) for s in path[len("/arduino"):].split("/") if s]
        if not segments:
            return self._send(h, 404, {}, b"")
        if self.fail_first > 0:
            self.fail_first -= 1
            h.connection.shutdown(2)  # reset before a reply
            return
        if not self.sketch_up:
            return self._send(h, 500, {}, b"Could not connect to YunServer 146 Connection refused")
        line = "/".join(segments) + "\r\n"
        with self._lock:
            self.lines.append(line)
            if segments[0].upper() in self.stall:
                time.sleep(self.socket_timeout)  # the Linux side's read times out: partial output is discarded
                return self._send(h, 500, {}, b"")
            word = segments[0].upper()
            reply = error_reply(self.force[word]) if word in self.force else self.sketch.answer(line)
            spaces = 0
            if segments[0].upper() == "MOVE" and not reply.startswith('{"err"'):
                spaces = int(self.move_s / self.keepalive_s)
                time.sleep(self.move_s)
        out = self.raw_output if self.raw_output is not None else sketch_output(reply, spaces)
        status, headers, body = yun_reply(out)
        self._send(h, status, headers, body)

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def yun():
    servers = []

    def start(**kw):
        servers.append(YunRest(**kw))
        return servers[-1]

    yield start
    for s in servers:
        s.close()


class PtyFirmware:
    """A real pty; a thread on the master side answers lines as the firmware's console does."""

    def __init__(self, move_s=0.0, banner=b""):
        self.sketch = new_sketch()
        self.move_s = move_s
        self.banner = banner      # written before every reply (boot chatter, garbage)
        self.mute = set()         # command words never answered
        self.delay = {}           # command word -> seconds before its reply is written
        self._later = []          # (time, text) of delayed replies
        self.lines = []
        self.master, self.slave = os.openpty()
        self.path = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._moving = None       # (deadline, asked) of a running MOVE
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _write(self, text):
        os.write(self.master, self.banner + text.encode() + b"\n")

    def _run(self):
        buf = b""
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], 0.02)
                if ready:
                    buf += os.read(self.master, 1024)
            except OSError:
                return
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._line(line.decode("latin-1").strip())
            now = time.monotonic()
            for item in [x for x in self._later if x[0] <= now]:
                self._later.remove(item)
                self._write(item[1])
            if self._moving and time.monotonic() >= self._moving[0]:
                asked = self._moving[1]
                self._moving = None
                self._write('{"move":%d,"done":%d,"ms":%d}' % (asked, asked, int(self.move_s * 1000)))

    def _line(self, line):
        if not line:
            return
        self.lines.append(line)
        word = line.split(",")[0].split("/")[0].upper()
        if word in self.mute:
            return
        if self._moving:
            if word == "STOP":
                asked = self._moving[1]
                self._moving = None
                self._write('{"stop":true,"was":"moving"}')
                self._write('{"move":%d,"done":0,"ms":100,"stopped":true}' % asked)
            elif word in ("STATUS", "IMU"):
                self._write(self.sketch.answer(line))
            else:
                self._write(error_reply("busy"))
            return
        reply = self.sketch.answer(line)
        if word in self.delay:
            self._later.append((time.monotonic() + self.delay[word], reply))
            return
        if word == "MOVE" and self.move_s > 0 and not reply.startswith('{"err"'):
            self._moving = (time.monotonic() + self.move_s, int(line.split(",")[-1]))
            return
        self._write(reply)

    def close(self):
        self._stop.set()
        self.thread.join(timeout=5)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def pty_firmware():
    ptys = []

    def start(**kw):
        ptys.append(PtyFirmware(**kw))
        return ptys[-1]

    yield start
    for p in ptys:
        p.close()
