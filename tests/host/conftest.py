"""Fixtures for the SDK's transport tests: the twin's own REST front (twin/rest.py, LuCI's rules) in front of a
simulated sketch's socket, and a real pty playing the firmware's console. Behind both, SimCrawler.answer gives the
firmware's replies; the HIL tests replace it with the real firmware in the rig."""
import json
import os
import select
import socket
import threading
import time

import pytest

from isas_crawler._errors import ERRORS
from isas_crawler.protocol import error_reply
from isas_crawler.sim import SimCrawler, default_scene_path, load_scene
from isas_crawler.twin.rest import RestFront
from isas_crawler.twin.uci import RestConfig, password_hash

HTTP_OF = {name: http for _c, (name, http, *_r) in ERRORS.items()}


_warm = []


def new_sketch(seed=0):
    if not _warm:
        # a throwaway sketch's first ping loads the acoustics kernels (numba) into this process once: 1-3 s, which
        # would otherwise fall into a test's first US and outlast the fake Yun's 0.5 s socket timeout
        SimCrawler(load_scene(default_scene_path()), seed=seed).answer("us/0/1")
        _warm.append(True)
    return SimCrawler(load_scene(default_scene_path()), seed=seed)


class SketchSocket:
    """The sketch's BridgeServer as the Linux side meets it (what bridge.py's 127.0.0.1:5555 leads to): one client
    at a time, its line read up to CR LF, the reply written as the firmware writes it (a CGI header block, a space
    every keepalive_s while a MOVE runs, the JSON object), then closed."""

    def __init__(self, yun):
        self.yun = yun
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            with conn:
                try:
                    self._client(conn)
                except OSError:
                    pass                  # the Linux side gave up on this client (its socket_timeout)

    def _client(self, conn):
        conn.settimeout(2.0)
        data = b""
        while not data.endswith(b"\r\n"):
            chunk = conn.recv(256)
            if not chunk:
                return
            data += chunk
        yun, line = self.yun, data.decode("latin-1")
        yun.lines.append(line)
        word = line.split("/")[0].strip().upper()
        if word in yun.stall:
            conn.settimeout(10.0)
            conn.recv(1)                  # never answers: waits until the Linux side closes
            return
        if yun.raw_output is not None:
            conn.sendall(yun.raw_output)
            return
        reply = error_reply(yun.force[word]) if word in yun.force else yun.sketch.answer(line)
        obj = json.loads(reply)
        status = HTTP_OF.get(obj.get("name"), 200) if next(iter(obj)) == "err" else 200
        conn.sendall(f"Status: {status}\r\nContent-Type: application/json\r\n\r\n".encode())
        if word == "MOVE" and status == 200 and yun.move_s > 0:
            end = time.monotonic() + yun.move_s
            while time.monotonic() < end:
                time.sleep(min(yun.keepalive_s, max(0.0, end - time.monotonic())))
                conn.sendall(b" ")
        conn.sendall(reply.encode())

    def close(self):
        self._stop.set()
        self.thread.join(timeout=5)
        self.sock.close()


class YunRest:
    """The Yún's REST side on 127.0.0.1: the twin's RestFront (uhttpd + LuCI's rules, auth) in front of a simulated
    sketch. Knobs: password (None: REST open), socket_timeout, sketch_up, stall, move_s/keepalive_s, fail_first,
    force, raw_output; what it saw: lines (reaching the sketch), auth_seen, clients_gone."""

    def __init__(self, password=None, socket_timeout=0.5):
        self.sketch = new_sketch()
        self.password = password
        self.sketch_up = True
        self.stall = set()        # command words the sketch never finishes (the Linux side answers 500)
        self.move_s = 0.0         # how long a MOVE takes; the sketch sends a space every keepalive_s meanwhile
        self.keepalive_s = 0.1
        self.force = {}           # command word -> error name the sketch answers instead (hardware faults, busy)
        self.raw_output = None    # bytes the sketch writes instead of a reply (no header block: 200 text/plain)
        self.lines = []           # what reached the sketch
        self._socket = SketchSocket(self)
        self._closed_port = socket.socket()       # bound, never listening: "Could not connect to YunServer"
        self._closed_port.bind(("127.0.0.1", 0))
        config = RestConfig(password is not None, password_hash(password or "arduino"), socket_timeout)
        self.rest = RestFront(self._sketch_port, config).start()

    def _sketch_port(self):
        return self._socket.port if self.sketch_up else self._closed_port.getsockname()[1]

    @property
    def fail_first(self):
        return self.rest._drops

    @fail_first.setter
    def fail_first(self, count):
        """This many requests are dropped before any reply (connection reset)."""
        self.rest._drops = 0
        self.rest.drop_next_requests(count)

    @property
    def auth_seen(self):
        return [auth for _method, _path, auth in self.rest.seen]

    @property
    def clients_gone(self):
        return self.rest.clients_gone

    @property
    def url(self):
        return self.rest.url

    def close(self):
        self.rest.stop()
        self._socket.close()
        self._closed_port.close()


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
