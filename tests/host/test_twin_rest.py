"""The twin's REST front over real HTTP: Yún path rules, LuCI reply rules, timeouts and secure_rest_api auth.

The far end is either a TCP server thread playing the sketch's socket, or the whole Linux side: the REST front,
the Bridge daemon on a real pty, and a thread on the pty's master speaking the MCU's half of the Bridge protocol.
"""

import os
import socket
import threading
import time

import pytest
import requests

from isas_crawler.twin.bridge import BridgeDaemon
from isas_crawler.twin.framing import FrameReader, encode
from isas_crawler.twin.rest import RestFront, parse_sketch_reply, sketch_line
from isas_crawler.twin.uci import RestConfig, UciError, load_rest_config, parse_uci, password_hash

HASH = password_hash("arduino")
SECURE = RestConfig(True, HASH, 5.0)
OPEN = RestConfig(False, HASH, 5.0)


class SketchSocket:
    """A TCP listener standing where the bridge's 127.0.0.1:5555 is; `behaviour(line, conn)` answers."""

    def __init__(self, behaviour):
        self.behaviour = behaviour
        self.lines = []
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve)
        self.thread.start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except socket.timeout:
                continue
            with conn:
                conn.settimeout(2)
                data = b""
                while not data.endswith(b"\r\n"):
                    chunk = conn.recv(100)
                    if not chunk:
                        break
                    data += chunk
                self.lines.append(data)
                self.behaviour(data, conn)

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.sock.close()


@pytest.fixture
def front():
    made = []

    def make(behaviour, config=SECURE, **kwargs):
        sketch = SketchSocket(behaviour)
        rest = RestFront(sketch.port, config, **kwargs).start()
        made.append((sketch, rest))
        return sketch, rest

    yield make
    for sketch, rest in made:
        rest.stop()
        sketch.close()


def json_reply(line, conn):
    conn.sendall(b"Status: 200\r\nContent-Type: application/json\r\n\r\n{\"echo\":\"" + line.strip() + b"\"}")


def test_path_rules():
    assert sketch_line("/arduino//us/0/10/?x=1") == b"us/0/10\r\n"
    assert sketch_line("/arduino/") is None
    assert sketch_line("/arduino") is None
    assert sketch_line("/arduino/move/%2D60/0") == b"move/-60/0\r\n"
    assert sketch_line("/arduino/%C3%A9") == b"\xc3\xa9\r\n"
    with pytest.raises(ValueError):
        sketch_line("/arduino/us%0D%0Amove")
    with pytest.raises(LookupError):
        sketch_line("/data/get")


def test_reply_rules():
    assert parse_sketch_reply(b"plain") == (200, [("Content-Type", "text/plain")], b"plain")
    assert parse_sketch_reply(b"x\r\ny") == (200, [("Content-Type", "text/plain")], b"x\r\ny")
    status, headers, body = parse_sketch_reply(b"Status: 201\r\nContent-Type: application/json\r\n"
                                               b"X-Where: http://host\r\n\r\n{\"ok\":1}\r\ntail")
    assert status == 201 and body == b"{\"ok\":1}\r\ntail"
    assert ("Content-Type", "application/json") in headers and ("X-Where", "http") in headers
    assert parse_sketch_reply(b"Status: 200\r\nContent-Type: text/plain") == (500, [], b"")
    assert parse_sketch_reply(b"Status: abc\r\n\r\n") == (500, [], b"")


def test_auth_401_403_200_hash_and_cookie(front):
    sketch, rest = front(json_reply)
    url = rest.url + "/arduino/status"
    r = requests.get(url, timeout=5)
    assert r.status_code == 401 and r.headers["WWW-Authenticate"] == 'Basic realm="arduino"'
    assert requests.get(url, auth=("root", "wrong"), timeout=5).status_code == 403
    assert requests.get(url, auth=("admin", "arduino"), timeout=5).status_code == 403
    assert requests.get(url, headers={"Authorization": "Basic !!!"}, timeout=5).status_code == 403
    r = requests.get(url, auth=("root", "arduino"), timeout=5)
    assert r.status_code == 200 and r.json() == {"echo": "status"}
    assert requests.get(url, auth=("root", HASH), timeout=5).status_code == 200
    assert requests.get(url + "?username=root&password=arduino", timeout=5).status_code == 200
    cookie = r.cookies["sysauth"]
    assert requests.get(url, cookies={"sysauth": cookie}, timeout=5).status_code == 200
    assert requests.get(url, cookies={"sysauth": "forged"}, timeout=5).status_code == 401
    assert sketch.lines.count(b"status\r\n") == 4       # refused requests never reach the sketch


def test_open_rest_needs_no_credentials(front):
    sketch, rest = front(json_reply, config=OPEN)
    assert requests.get(rest.url + "/arduino/us/0/3", timeout=5).json() == {"echo": "us/0/3"}


def test_zero_segments_404_and_bad_path_400_without_the_sketch(front):
    sketch, rest = front(json_reply)
    auth = ("root", "arduino")
    assert requests.get(rest.url + "/arduino//", auth=auth, timeout=5).status_code == 404
    assert requests.get(rest.url + "/other", auth=auth, timeout=5).status_code == 404
    r = requests.get(rest.url + "/arduino/us%0A0", auth=auth, timeout=5)
    assert r.status_code == 400 and r.json() == {"err": 6, "name": "bad_character"}
    assert sketch.lines == []


def test_plain_reply_and_jsonp(front):
    def plain(line, conn):
        conn.sendall(b"just text")
    sketch, rest = front(plain, config=OPEN)
    r = requests.get(rest.url + "/arduino/x", timeout=5)
    assert r.status_code == 200 and r.text == "just text" and r.headers["Content-Type"] == "text/plain"
    sketch2, rest2 = front(json_reply, config=OPEN)
    assert requests.get(rest2.url + "/arduino/x?callback=cb", timeout=5).text == 'cb({"echo":"x"})'


def test_read_timeout_gives_500_empty(front):
    config = RestConfig(False, HASH, 0.3)

    def slow(line, conn):
        conn.sendall(b"Status: 200\r\n")
        time.sleep(0.8)

    sketch, rest = front(slow, config=config)
    start = time.monotonic()
    r = requests.get(rest.url + "/arduino/status", timeout=5)
    assert r.status_code == 500 and r.content == b""
    assert time.monotonic() - start < 0.8


def test_keepalive_spaces_keep_a_long_reply_alive(front):
    config = RestConfig(False, HASH, 0.3)

    def move(line, conn):
        conn.sendall(b"Status: 200\r\nContent-Type: application/json\r\n\r\n")
        for _ in range(4):
            time.sleep(0.15)
            conn.sendall(b" ")
        conn.sendall(b"{\"move\":1,\"done\":1,\"ms\":600}")

    sketch, rest = front(move, config=config)
    r = requests.get(rest.url + "/arduino/move/0/0/0/0/100/1", timeout=5)
    assert r.status_code == 200 and r.json() == {"move": 1, "done": 1, "ms": 600}


def test_script_timeout_bounds_an_endless_reply(front):
    def endless(line, conn):
        try:
            for _ in range(40):
                conn.sendall(b" ")
                time.sleep(0.05)
        except OSError:
            pass

    sketch, rest = front(endless, config=OPEN, script_timeout=0.5)
    start = time.monotonic()
    assert requests.get(rest.url + "/arduino/x", timeout=5).status_code == 500
    assert time.monotonic() - start < 1.5


class SketchClock:
    """The sketch's time as the twin gives it (RestFront's clock): the wall clock times `rate` (0: time stands,
    a busy host holding the twin's time), or a failure (the rig gone)."""

    def __init__(self, rate):
        self.rate = rate
        self.t0 = time.monotonic()

    def __call__(self):
        if self.rate is None:
            raise RuntimeError("rig is not running")
        return (time.monotonic() - self.t0) * self.rate


def test_timeouts_count_the_sketchs_time(front):
    """socket_timeout counts the sketch's clock, as on the robot: a twin running at a fifth of the wall clock
    answers in 0.8 s of wall time what took it 0.16 s of its own, within a 0.3 s socket_timeout; a sketch whose
    clock runs 4x the wall clock is given up after 0.3 s of its time (under 0.3 s of wall time); time that stands
    still (the world holding the rig's time) ends at WALL_BACKSTOP times the limit in wall time; a clock that
    fails leaves the wall clock's limit."""
    from isas_crawler.twin import rest as restmod
    config = RestConfig(False, HASH, 0.3)

    def late(line, conn):
        time.sleep(0.8)
        try:
            json_reply(line, conn)
        except OSError:
            pass

    def silent(line, conn):
        time.sleep(restmod.WALL_BACKSTOP * 0.3 + 0.5)

    _, slow_twin = front(late, config=config, clock=SketchClock(0.2))
    r = requests.get(slow_twin.url + "/arduino/status", timeout=5)
    assert r.status_code == 200 and r.json() == {"echo": "status"}
    _, fast_twin = front(late, config=config, clock=SketchClock(4.0))
    start = time.monotonic()
    assert requests.get(fast_twin.url + "/arduino/status", timeout=5).status_code == 500
    assert time.monotonic() - start < 0.3
    _, held = front(silent, config=config, clock=SketchClock(0.0))
    start = time.monotonic()
    assert requests.get(held.url + "/arduino/status", timeout=5).status_code == 500
    assert restmod.WALL_BACKSTOP * 0.3 <= time.monotonic() - start < restmod.WALL_BACKSTOP * 0.3 + 0.4
    _, gone = front(late, config=config, clock=SketchClock(None))
    start = time.monotonic()
    assert requests.get(gone.url + "/arduino/status", timeout=5).status_code == 500
    assert 0.3 <= time.monotonic() - start < 0.8


def test_no_listener_gives_500_could_not_connect():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with RestFront(port, OPEN) as rest:
        r = requests.get(rest.url + "/arduino/status", timeout=5)
    assert r.status_code == 500 and r.text.startswith("Could not connect to YunServer 111")


def test_uci_config_of_the_project_and_bad_files(tmp_path):
    config = load_rest_config()
    assert config == RestConfig(True, HASH, 5.0)
    assert config.with_password("pw").password_sha256 == password_hash("pw")
    assert parse_uci("config arduino\n\toption a 'b c'\n\tlist l x\n\tlist l y\n") == \
        [("arduino", None, {"a": "b c", "l": ["x", "y"]})]
    bad = tmp_path / "arduino"
    for text in ("option a b\n", "config arduino\n\toption secure_rest_api maybe\n",
                 "config arduino\n\toption password short\n", "config other\n",
                 "config arduino\n\toption secure_rest_api false\n\toption socket_timeout x\n"):
        bad.write_text(text)
        with pytest.raises(UciError):
            load_rest_config(bad)
    with pytest.raises(UciError, match="cannot read"):
        load_rest_config(tmp_path / "missing")


class McuServer:
    """The MCU's BridgeServer on the pty master: N, then poll k; per client read its line with K, answer with l, j."""

    def __init__(self, master, answer):
        self.reader = FrameReader(master)
        self.master = master
        self.answer = answer
        self.index = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def call(self, payload):
        for _ in range(20):
            os.write(self.master, encode(self.index, payload))
            frame = self.reader.read_frame(0.2)
            if frame is not None and frame[0] == self.index:
                self.index = (self.index + 1) & 0xFF
                return frame[1]
        raise AssertionError(f"no reply to {payload!r}")

    def _run(self):
        self.index = 0
        os.write(self.master, encode(0, b"XX100"))
        assert self.reader.read_frame(2) == (0, b"\x00161")
        self.index = 1
        assert self.call(b"N\x15\xb3127.0.0.1") == b"\x01"
        while not self.stop.is_set():
            got = self.call(b"k")
            if not got:
                time.sleep(0.01)
                continue
            cid, line = got[0], b""
            while not line.endswith(b"\r\n"):
                line += self.call(b"K" + bytes((cid, 64)))
            self.call(b"l" + bytes((cid,)) + self.answer(line))
            self.call(b"j" + bytes((cid,)))


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def daemon_on_a_pty(**kwargs):
    """(master, slave, daemon, stop event, thread): the Bridge daemon serving a real pty's slave in a thread."""
    import tty
    master, slave = os.openpty()
    tty.setraw(slave)
    daemon = BridgeDaemon(slave, **kwargs)
    stop = threading.Event()
    thread = threading.Thread(target=daemon.run, args=(stop.is_set,))
    thread.start()
    return master, slave, daemon, stop, thread


def test_whole_linux_side_over_a_pty():
    port = free_port()
    master, slave, daemon, stop, thread = daemon_on_a_pty(port_map={5555: port})
    mcu = McuServer(master, lambda line: b"Status: 409\r\nContent-Type: application/json\r\n\r\n"
                                         b"{\"err\":8,\"name\":\"busy\",\"line\":\"" + line.strip() + b"\"}")
    try:
        with RestFront(port, SECURE) as rest:
            deadline = time.monotonic() + 5
            while True:
                r = requests.get(rest.url + "/arduino/US/0/10", auth=("root", "arduino"), timeout=6)
                if r.status_code != 500 or time.monotonic() > deadline:
                    break
                time.sleep(0.05)                    # the MCU thread has not sent N yet
            assert r.status_code == 409
            assert r.json() == {"err": 8, "name": "busy", "line": "US/0/10"}
    finally:
        mcu.stop.set()
        mcu.thread.join(5)
        stop.set()
        thread.join(2)
        os.close(master)
        os.close(slave)
    assert daemon.stats["executed"] >= 6 and daemon.stats["crc_errors"] == 0


def test_data_and_mailbox_through_the_bridge_json_server():
    """LuCI's /data and /mailbox: the same datastore and mailbox the sketch reaches with Bridge.put/get, Mailbox."""
    json_port = free_port()
    master, slave, daemon, stop, thread = daemon_on_a_pty(json_port=json_port)
    mcu = McuServer(master, lambda line: b"")
    mcu.stop.set()                                   # no server loop: this test makes the MCU's calls itself
    mcu.thread.join(5)
    try:
        with RestFront(1, SECURE, data_port=json_port) as rest:
            auth = ("root", "arduino")
            assert requests.get(rest.url + "/data/get/k", timeout=5).status_code == 401
            assert requests.get(rest.url + "/data/get/k", auth=("root", "x"), timeout=5).status_code == 403
            r = requests.get(rest.url + "/data/put/k/v%20one/two", auth=auth, timeout=5)
            assert r.status_code == 200 and r.json() == {"response": "put", "key": "k", "value": "v one/two"}
            r = requests.get(rest.url + "/data/get/k", auth=auth, timeout=5)
            assert r.json() == {"response": "get", "key": "k", "value": "v one/two"}
            assert mcu.call(b"dk") == b"v one/two"                      # Bridge.get sees the REST put
            assert mcu.call(b"Dled\xfe13") == b"\x01"                    # Bridge.put, seen by REST
            assert requests.get(rest.url + "/data/get", auth=auth, timeout=5).json() == \
                {"response": "get", "value": {"k": "v one/two", "led": "13"}}
            r = requests.get(rest.url + "/data/delete/k", auth=auth, timeout=5)
            assert r.json() == {"response": "delete", "key": "k", "value": "v one/two"}
            assert requests.get(rest.url + "/data/get/k", auth=auth, timeout=5).json()["value"] is None
            assert requests.get(rest.url + "/data/frob/k", auth=auth, timeout=5).status_code == 400
            r = requests.get(rest.url + "/mailbox/hello", auth=auth, timeout=5)
            assert r.status_code == 200 and r.content == b""
            deadline = time.monotonic() + 2
            while mcu.call(b"n") == b"\x00\x00" and time.monotonic() < deadline:
                time.sleep(0.02)
            assert mcu.call(b"n") == b"\x00\x05" and mcu.call(b"m") == b"hello" and mcu.call(b"n") == b"\x00\x00"
    finally:
        stop.set()
        thread.join(2)
        os.close(master)
        os.close(slave)
    with RestFront(1, OPEN, data_port=json_port) as rest:       # no bridge running: LuCI's "nil socket"
        r = requests.get(rest.url + "/data/get/k", timeout=5)
        assert r.status_code == 500 and r.text.startswith("nil socket")


def test_settings_are_read_per_request(tmp_path, front):
    path = tmp_path / "arduino"
    path.write_text(OPEN.to_uci())
    sketch, rest = front(json_reply, config=lambda: load_rest_config(path))
    assert requests.get(rest.url + "/arduino/status", timeout=5).status_code == 200
    path.write_text(SECURE.to_uci())                 # what `uci commit arduino` does on the Yún
    assert requests.get(rest.url + "/arduino/status", timeout=5).status_code == 401
    assert requests.get(rest.url + "/arduino/status", auth=("root", "arduino"), timeout=5).status_code == 200


def test_uci_tool_stages_then_commits(tmp_path, capsys):
    from isas_crawler.twin.uci import DEFAULT_PATH, uci_main
    conf, save = tmp_path / "config", tmp_path / "save"
    conf.mkdir()
    (conf / "arduino").write_text(DEFAULT_PATH.read_text())
    uci = lambda *args: uci_main(["-c", str(conf), "-P", str(save), *args])  # noqa: E731
    assert uci("set", "arduino.@arduino[0].secure_rest_api=false") == 0
    assert uci("get", "arduino.@arduino[0].secure_rest_api") == 0
    assert capsys.readouterr().out == "false\n"
    assert load_rest_config(conf / "arduino").secure_rest_api, "staged only, until uci commit"
    assert uci("commit", "arduino") == 0
    assert load_rest_config(conf / "arduino") == OPEN
    assert uci("get", "arduino.@arduino[1].password") == 1
    assert "Entry not found" in capsys.readouterr().err
    assert uci("-q", "get", "nothing.x") == 1 and capsys.readouterr().err == ""
    assert uci("set", "arduino.@arduino[0].password=" + password_hash("pw")) == 0
    assert uci("revert", "arduino") == 0 and uci("commit", "arduino") == 0
    assert load_rest_config(conf / "arduino").password_sha256 == HASH
    assert uci("show", "arduino") == 0
    assert "arduino.@arduino[0].secure_rest_api='false'" in capsys.readouterr().out
