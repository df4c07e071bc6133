"""The REST front: `/arduino/<path>` served by the Yún's rules (docs/bridge.md, "The REST front").

uhttpd's alias + LuCI's board_plain_socket, emulated: the non-empty path segments joined by '/' plus CR LF go to the
sketch through the bridge's listener (127.0.0.1:5555 on the robot); everything the sketch writes is read until it
closes, each read limited to socket_timeout (5 s of the sketch's time, else HTTP 500 with an empty body; RestFront's
clock); a `Status:` header block becomes
the HTTP status and headers. Zero segments give 404 without contacting the sketch. Authentication is LuCI's
sysauth for secure_rest_api: HTTP Basic (or username/password parameters, or the sysauth cookie) as root with the root
password or its SHA-256 hex; none gives 401 with `WWW-Authenticate: Basic realm="arduino"`, wrong ones 403.

`/data/get[/KEY]`, `/data/put/KEY/VALUE`, `/data/delete/KEY` and `/mailbox/MESSAGE` (uhttpd's other two aliases) go,
with the same authentication, to the bridge's JSON server (127.0.0.1:5700 on the robot) as LuCI's
storage_send_request and build_bridge_mailbox_request do: one JSON request, its JSON reply passed on with 200
(`/mailbox`: 200 with no body). Decision: segments after VALUE are part of it (joined by '/'); a path without the
key a command needs is 400; the bridge not running is 500 as LuCI's "nil socket" error.

The settings are read per request when `config` is a callable (the twin passes its sandbox's /etc/config/arduino),
so `uci set … && uci commit arduino` applies to the next request, as LuCI builds its dispatch tree per request.

Decision (the Yún's behaviour is unconfirmed): the path is %-decoded before it is split, as uhttpd decodes URLs; a
decoded CR or LF would forge a second line to the sketch, so such a path is refused here with 400 bad_character.
"""

import base64
import binascii
import collections
import hmac
import json
import logging
import secrets
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote_to_bytes, urlsplit

from ..errors import ERROR_BY_NAME
from .uci import load_rest_config, password_hash

log = logging.getLogger("isas_crawler.twin.rest")

ALIASES = ("arduino", "data", "mailbox")   # uhttpd's aliases to LuCI (/etc/httpd.conf on the Yún)
SCRIPT_TIMEOUT_S = 60.0        # uhttpd's script_timeout: the CGI is killed after this, whatever the sketch does
READ_SLICE_S = 0.1             # wall seconds between two looks at the clock while a read from the sketch waits
WALL_BACKSTOP = 4.0            # with a sketch clock: the limits also end after this many times as long in wall time
MAX_REPLY = 1 << 20            # NOTE: bounded; the sketch's replies are a few hundred bytes
MAX_BODY = 1 << 16
BAD_CHARACTER = ERROR_BY_NAME["bad_character"]


def _error_json(code, name):
    return json.dumps({"err": code, "name": name}, separators=(",", ":")).encode()


def route(path):
    """(alias, decoded non-empty segments) of a request path: alias is 'arduino', 'data' or 'mailbox'.

    LookupError for any other path; ValueError when the decoded path holds CR or LF.
    """
    raw = urlsplit(path).path
    for alias in ALIASES:
        prefix = "/" + alias
        if raw == prefix or raw.startswith(prefix + "/"):
            decoded = unquote_to_bytes(raw[len(prefix):])
            if b"\r" in decoded or b"\n" in decoded:
                raise ValueError("CR or LF in the path")
            return alias, [s for s in decoded.split(b"/") if s]
    raise LookupError(raw)


def data_request(alias, segments):
    """The JSON server request for a /data or /mailbox path's segments; ValueError names what is missing."""
    words = [s.decode("utf-8", "replace") for s in segments]
    if alias == "mailbox":
        if not words:
            raise ValueError("no message: /mailbox/<message>")
        return {"command": "raw", "data": "/".join(words)}
    command = words[0] if words else ""
    if command == "get" and len(words) <= 2:
        return {"command": "get", **({"key": words[1]} if len(words) == 2 else {})}
    if command == "put" and len(words) >= 3:
        return {"command": "put", "key": words[1], "value": "/".join(words[2:])}
    if command == "delete" and len(words) == 2:
        return {"command": "delete", "key": words[1]}
    raise ValueError("use /data/get[/KEY], /data/put/KEY/VALUE or /data/delete/KEY")


def sketch_line(path):
    """Bytes the sketch receives for a request path (query removed), or None for zero segments.

    LookupError for a path outside /arduino; ValueError when the decoded path holds CR or LF.
    """
    alias, segments = route(path)
    if alias != "arduino":
        raise LookupError(path)
    if not segments:
        return None
    return b"/".join(segments) + b"\r\n"


def parse_sketch_reply(data):
    """(status, headers [(k, v)], body) for what the sketch wrote, by LuCI's rules; status 500 on a bad header block."""
    lines = data.split(b"\r\n")
    if len(lines) == 1 or not lines[0].startswith(b"Status"):
        return 200, [("Content-Type", "text/plain")], data
    status, headers = 200, []
    for number, line in enumerate(lines):
        if line == b"":
            body = b"\r\n".join(lines[number + 1:])
            break
        key, sep, value = line.decode("latin-1").partition(":")
        value = value.split(":")[0].strip()      # NOTE: LuCI cuts a header value at its next ':'
        if not sep:
            continue
        if key.strip().lower() == "status":
            try:
                status = int(value.split()[0])
            except (ValueError, IndexError):
                return 500, [], b""
            if not 100 <= status <= 599:
                return 500, [], b""
        else:
            headers.append((key.strip(), value))
    else:
        return 500, [], b""                       # no empty line: LuCI's body step fails
    return status, headers, body


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_version = "uhttpd-twin"
    sys_version = ""

    def log_message(self, fmt, *args):
        log.debug("%s %s", self.address_string(), fmt % args)

    def do_GET(self):
        front = self.server.front
        front.seen.append((self.command, self.path, self.headers.get("Authorization")))
        if front.take_drop():
            self.close_connection = True
            self.connection.shutdown(2)          # fault: the connection reset before any reply
            return
        try:
            self._serve()
        except (BrokenPipeError, ConnectionResetError):
            front.clients_gone += 1              # the client gave up first (its timeout); the reply is dropped
            self.close_connection = True

    do_POST = do_PUT = do_DELETE = do_GET

    # --- replies
    def _reply(self, status, body=b"", content_type="text/plain", headers=()):
        self.send_response(status)
        names = {k.lower() for k, _ in headers}
        if "content-type" not in names:
            self.send_header("Content-Type", content_type)
        for key, value in headers:
            self.send_header(key, value)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    # --- request
    def _read_body(self):
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = 0
        if length <= 0:
            return b""
        if length > MAX_BODY:
            self.close_connection = True
            return b""
        return self.rfile.read(length)

    def _credentials(self, query, form):
        """(user, password) offered, 'cookie' for a valid session, or None."""
        front = self.server.front
        header = self.headers.get("Authorization")
        if header:
            scheme, _, token = header.partition(" ")
            if scheme.lower() != "basic":
                return ("", "")
            try:
                user, _, password = base64.b64decode(token.strip(), validate=True).decode("utf-8").partition(":")
            except (binascii.Error, UnicodeDecodeError):
                return ("", "")
            return (user, password)
        for params in (form, query):
            if "username" in params or "password" in params:
                return (params.get("username", [""])[0], params.get("password", [""])[0])
        for part in (self.headers.get("Cookie") or "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == "sysauth" and front.session_valid(value):
                return "cookie"
        return None

    def _serve(self):
        front = self.server.front
        body = self._read_body()
        try:
            alias, segments = route(self.path)
        except LookupError:
            self._reply(404, b"No page is registered at this path in the twin.\n")
            return
        except ValueError:
            self._reply(400, _error_json(BAD_CHARACTER, "bad_character"), "application/json")
            return
        split = urlsplit(self.path)
        query = parse_qs(split.query)
        form = {}
        if self.headers.get("Content-Type", "").startswith("application/x-www-form-urlencoded"):
            form = parse_qs(body.decode("latin-1"))
        extra = []
        config = front.config
        if config.secure_rest_api:
            offered = self._credentials(query, form)
            if offered is None:
                self._reply(401, b"Authorization Required\n",
                            headers=[("WWW-Authenticate", 'Basic realm="arduino"')])
                return
            if offered != "cookie":
                if not front.password_ok(*offered, config=config):
                    self._reply(403, b"Forbidden: wrong user name or password\n")
                    return
                extra.append(("Set-Cookie", f"sysauth={front.new_session()}; path=/"))
        if alias != "arduino":
            self._serve_data(alias, segments, config, extra)
            return
        if not segments:
            self._reply(404, b"No command given: /arduino/<command>\n", headers=extra)
            return
        status, headers, reply = front.call_sketch(b"/".join(segments) + b"\r\n", config)
        callback = (query.get("callback") or query.get("jsonp") or [None])[0]
        if callback and any(k.lower() == "content-type" and v.startswith("application/json") for k, v in headers):
            reply = callback.encode("latin-1", "replace") + b"(" + reply + b")"
        self._reply(status, reply, headers=headers + extra)

    def _serve_data(self, alias, segments, config, extra):
        try:
            request = data_request(alias, segments)
        except ValueError as exc:
            self._reply(400, f"{exc}\n".encode(), headers=extra)
            return
        status, reply = self.server.front.call_json_server(request, config)
        if status != 200:
            self._reply(status, reply, headers=extra)
        elif alias == "mailbox":
            self._reply(200, b"", headers=extra)
        else:
            self._reply(200, reply, "application/json", headers=extra)


class RestFront:
    """HTTP server on 127.0.0.1 in front of the bridge listener at 127.0.0.1:bridge_port.

    bridge_port: a port number, or a callable giving the port the bridge listens on now. before_call(line): run
    before each line goes to the sketch (the Twin brings its world up to date there and draws a MOVE's walking
    errors); its errors are logged, not raised.
    clock: the sketch's time in seconds (the twin passes the rig's simulated time); socket_timeout and
    script_timeout count it, as they count the real sketch's time on the robot, so a host too busy to run the twin
    at its pace does not turn a slow sketch into HTTP 500s the robot would not give; each also ends after
    WALL_BACKSTOP times as long in wall time (a rig whose time stands). None: the wall clock.
    config: a RestConfig, or a callable giving the one in force now (read per request). data_port: the bridge's
    JSON server for /data and /mailbox (a number or a callable; None: those paths answer 500).
    """

    def __init__(self, bridge_port, config=None, port=0, script_timeout=SCRIPT_TIMEOUT_S, before_call=None,
                 data_port=None, clock=None):
        self._bridge_port = bridge_port
        self.clock = clock
        self._data_port = data_port
        self.before_call = before_call
        self._config = config if config is not None else load_rest_config()
        self.script_timeout = script_timeout
        self._server = ThreadingHTTPServer(("127.0.0.1", port), _Handler)
        self._server.daemon_threads = True
        self._server.front = self
        self._sessions = set()
        self._lock = threading.Lock()
        self._thread = None
        self._drops = 0
        self.calls = 0
        self.clients_gone = 0                         # replies dropped because the HTTP client had gone
        self.seen = collections.deque(maxlen=1000)     # (method, path, Authorization header) of recent requests

    @property
    def bridge_port(self):
        port = self._bridge_port
        return port() if callable(port) else port

    @property
    def config(self):
        """The RestConfig in force now."""
        config = self._config
        return config() if callable(config) else config

    @property
    def port(self):
        return self._server.server_address[1]

    @property
    def url(self):
        """Base URL as the SDK takes it (Crawler.connect)."""
        return f"http://127.0.0.1:{self.port}"

    def start(self):
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="twin-rest", daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._server.shutdown()
        self._server.server_close()
        if self._thread is not None:
            self._thread.join(2.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # --- faults the tests put on the Linux side
    def drop_next_requests(self, count):
        """Reset the next `count` HTTP connections before any reply (uhttpd going away mid-request)."""
        with self._lock:
            self._drops += int(count)

    def take_drop(self):
        with self._lock:
            if self._drops > 0:
                self._drops -= 1
                return True
            return False

    # --- auth
    def password_ok(self, user, password, config=None):
        if user != "root":
            return False
        stored = (config or self.config).password_sha256
        if len(password) == 64 and hmac.compare_digest(password.lower(), stored):
            return True
        return hmac.compare_digest(password_hash(password), stored)

    def new_session(self):
        token = secrets.token_hex(16)
        with self._lock:
            self._sessions.add(token)
        return token

    def session_valid(self, token):
        with self._lock:
            return token in self._sessions

    # --- the sketch
    def call_json_server(self, request, config=None):
        """(status, body) of one request to the bridge's JSON server: 200 and its JSON reply (b'' for none)."""
        port = self._data_port() if callable(self._data_port) else self._data_port
        timeout = (config or self.config).socket_timeout
        if port is None:
            return 500, b"nil socket, no JSON server\n"
        try:
            sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        except OSError as exc:
            return 500, f"nil socket, {exc.errno or ''} {exc.strerror or exc}\n".encode()
        decoder = json.JSONDecoder()
        with sock:
            try:
                sock.sendall(json.dumps(request, separators=(",", ":")).encode("utf-8") + b"\n")
                if request.get("command") == "raw":
                    return 200, b""             # LuCI's mailbox call waits for no answer
                data = bytearray()
                while len(data) < MAX_REPLY:
                    chunk = sock.recv(4096)
                    if not chunk:
                        break
                    data += chunk
                    try:
                        reply, _ = decoder.raw_decode(data.decode("utf-8", "replace").lstrip())
                    except ValueError:
                        continue
                    return 200, json.dumps(reply, separators=(",", ":")).encode("utf-8")
            except OSError as exc:
                log.info("JSON server call failed: %s", exc)
        return 500, b"Empty response\n"

    def call_sketch(self, line, config=None):
        """(status, headers, body) for one line sent to the sketch, by LuCI's board_plain_socket rules."""
        self.calls += 1
        if self.before_call is not None:
            try:
                self.before_call(line)
            except Exception as exc:             # NOTE: the request still goes through; the world logs its own
                log.warning("before_call failed: %r", exc)
        timeout = (config or self.config).socket_timeout
        try:
            sock = socket.create_connection(("127.0.0.1", self.bridge_port), timeout=timeout)
        except OSError as exc:
            message = f"Could not connect to YunServer {exc.errno or 0} {exc.strerror or exc}"
            return 500, [("Content-Type", "text/plain")], message.encode()
        data = bytearray()
        sketch = _Limits(self.clock, timeout, self.script_timeout)
        with sock:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                sock.sendall(line)
                while True:
                    sock.settimeout(READ_SLICE_S)
                    try:
                        chunk = sock.recv(4096)
                    except socket.timeout:
                        chunk = None
                    if chunk == b"":
                        break
                    if chunk:
                        data += chunk
                    over = sketch.over(bool(chunk))
                    if over:
                        log.info("sketch read timed out (%s) for %r; HTTP 500", over, bytes(line))
                        return 500, [], b""
                    if len(data) > MAX_REPLY:
                        log.warning("sketch reply over %d B; HTTP 500", MAX_REPLY)
                        return 500, [], b""
            except OSError as exc:
                log.info("sketch connection failed: %s; HTTP 500", exc)
                return 500, [], b""
        return parse_sketch_reply(bytes(data))


class _Limits:
    """socket_timeout per read and script_timeout per request, counted on the sketch's clock (RestFront's clock),
    each also ended by WALL_BACKSTOP times as long in wall time; no clock, or one that fails (the rig gone): the
    wall clock's limits alone."""

    def __init__(self, clock, per_read, whole):
        self.clock, self.per_read, self.whole = clock, per_read, whole
        self.wall_start = self.wall_last = time.monotonic()
        self.start = self.last = self._now()

    def _now(self):
        """The sketch's time, or None when there is no clock (or it just failed: then none from now on)."""
        if self.clock is None:
            return None
        try:
            return float(self.clock())
        except Exception:  # NOTE: the rig gone or not answering: the wall clock decides from now on
            self.clock = None
            return None

    def over(self, read=False):
        """Which limit has run out ('script_timeout', '5 s per read', each '… (wall clock)'), or None; read: bytes
        came just now, so the per-read limit starts again (one look at each clock either way)."""
        wall = time.monotonic()
        now = self._now()
        if read:
            self.wall_last, self.last = wall, now
        factor = 1.0
        if now is not None:
            if now - self.start >= self.whole:
                return "script_timeout"
            if now - self.last >= self.per_read:
                return f"{self.per_read:g} s per read"
            factor = WALL_BACKSTOP
        if wall - self.wall_start >= factor * self.whole:
            return "script_timeout (wall clock)"
        if wall - self.wall_last >= factor * self.per_read:
            return f"{self.per_read:g} s per read (wall clock)"
        return None
