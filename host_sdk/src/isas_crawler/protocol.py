"""The command protocol's codec (docs/protocol.md): build checked commands, parse lines as the firmware does, decode
replies.

`parse_line` follows the firmware's grammar so the tests can check, against tests/protocol/vectors.tsv, that every
line the SDK sends means to the firmware what the SDK meant.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass

from . import limits
from .calibration import FIRMWARE_SERVOS
from .errors import ERROR_BY_NAME, ProtocolError, argument_error, firmware_error
from .gait import MOVE_FIELDS

LINE_MAX = limits.LINE_MAX  # bytes of one command line without its terminator
_BLANKS = " \t"
_SEPARATORS = ",/"
_NUMBER = re.compile(r"[+-]?[0-9]+")  # any number of digits: a long one is out of range, not "not a number"
_LETTERS = re.compile(r"[A-Za-z]+")
_SEPARATOR = re.compile(r"[ \t]*[,/][ \t]*|[ \t]+")  # a ',' or '/' with blanks around it, or blanks alone


@dataclass(frozen=True)
class Arg:
    name: str
    lo: int
    hi: int


def _servo_limits(index):
    """That servo's pulse limits as the firmware was built (config.h)."""
    s = FIRMWARE_SERVOS[index]
    return s.min_us, s.max_us


@dataclass(frozen=True)
class Spec:
    args: tuple[Arg, ...]
    required: int
    defaults: tuple[int, ...] = ()  # filled in for missing optional arguments, in order
    reply_key: str = ""


# MOVE's feet are -100..100 % of a servo's travel around its 50 % rest, the heights 0..100 % (docs/protocol.md),
# as config.h sets them.
_FOOT = (-limits.MOVE_FOOT_MAX, limits.MOVE_FOOT_MAX)
_HEIGHT = (0, limits.MOVE_HEIGHT_MAX)
_MOVE_RANGES = (_FOOT, _FOOT, _FOOT, _HEIGHT, _HEIGHT, (1, limits.MOVE_MAX_COUNT))
SPECS = {
    "US": Spec((Arg("sensor", 0, limits.SONAR_COUNT - 1), Arg("readings", 1, limits.SONAR_MAX_READINGS)), 1, (1,),
               "us"),
    "MOVE": Spec(tuple(Arg(name, lo, hi) for name, (lo, hi) in zip(MOVE_FIELDS, _MOVE_RANGES)), 6, (), "move"),
    "IMU": Spec((), 0, (), "ax_mg"),
    "STATUS": Spec((), 0, (), "fw"),
    "STOP": Spec((), 0, (), "stop"),
    "SERVO": Spec((Arg("servo", 0, limits.SERVO_COUNT - 1), Arg("us", 0, 65535)), 1, (), "servo"),
    "CONSOLE": Spec((Arg("mode", 0, 1),), 0, (), "console"),
}
READ_ONLY = {"US", "IMU", "STATUS", "STOP"}  # safe to retry; SERVO and CONSOLE only without their value


@dataclass(frozen=True)
class Command:
    word: str
    args: tuple[int, ...] = ()

    @property
    def line(self) -> str:
        """The console form, e.g. MOVE,-60,0,0,0,100,1."""
        return ",".join((self.word, *map(str, self.args)))

    @property
    def path(self) -> str:
        """The REST path after /arduino/, e.g. move/-60/0/0/0/100/1."""
        return "/".join((self.word.lower(), *map(str, self.args)))

    @property
    def moves_robot(self) -> bool:
        return self.word == "MOVE" or (self.word == "SERVO" and len(self.args) == 2)

    @property
    def retry_safe(self) -> bool:
        """Reads may be retried; anything that moves or stores is not."""
        if self.word in READ_ONLY:
            return True
        return (self.word, len(self.args)) in (("SERVO", 1), ("CONSOLE", 0))

    @property
    def reply_key(self) -> str:
        return SPECS[self.word].reply_key

    def __str__(self):
        return self.line


def _check_ranges(word, args, command=None):
    spec = SPECS[word]
    for a, v in zip(spec.args, args):
        lo, hi = _servo_limits(args[0]) if (word, a.name) == ("SERVO", "us") else (a.lo, a.hi)
        if not lo <= v <= hi:
            raise argument_error("out_of_range", f"{word} {a.name}={v} outside {lo}..{hi}", command)


def command(word: str, *args: int) -> Command:
    """A validated Command (ranges as the firmware checks them); raises ArgumentError."""
    w = str(word).upper()
    if w not in SPECS:
        raise argument_error("unknown_command", f"{word!r} is not a command ({', '.join(SPECS)})")
    spec = SPECS[w]
    ints = []
    for v in args:
        if isinstance(v, bool) or not isinstance(v, int):
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            else:
                raise argument_error("not_a_number", f"{w} takes integers, got {v!r}")
        ints.append(v)
    if not spec.required <= len(ints) <= len(spec.args):
        raise argument_error("bad_argument_count",
                             f"{w} takes {spec.required}..{len(spec.args)} arguments, got {len(ints)}")
    ints += spec.defaults[len(ints) - spec.required:len(spec.args) - spec.required]
    _check_ranges(w, ints)
    return Command(w, tuple(ints))


def parse_line(line) -> Command | None:
    """Parse one request line (terminator optional) as the firmware does; None for an empty line.

    The steps of docs/protocol.md ("Requests"), in the firmware's order (firmware/lib/protocol/protocol.cpp);
    tests/protocol/vectors.tsv and the differential fuzz test (tests/fuzz) hold the two to the same answers.
    Raises ArgumentError with the firmware's error name (docs/errors.csv) otherwise.
    """
    raw = line.encode("utf-8") if isinstance(line, str) else bytes(line)  # a str as a UTF-8 terminal sends it
    if raw.endswith(b"\n"):  # without its LF, the line is read as if one followed
        raw = raw[:-1]
    if raw.endswith(b"\r"):  # CR LF ends a line like LF; any other CR is a byte of the line
        raw = raw[:-1]
    if len(raw) > LINE_MAX:
        raise argument_error("line_too_long", f"{len(raw)} bytes, at most {LINE_MAX}")
    if not raw:
        return None
    if any(not (0x20 <= c < 0x7F or c == 0x09) for c in raw):
        raise argument_error("bad_character", "a byte outside printable ASCII")
    text = raw.decode("ascii").strip(_BLANKS)
    if not text:
        raise argument_error("empty_command", "no command word")
    m = _LETTERS.match(text)
    if not m:
        if text[0] in _SEPARATORS:
            raise argument_error("empty_command", "no command word before the separator")
        raise argument_error("unknown_command", f"{text!r} does not start with a command word")
    rest = text[m.end():]
    if rest and rest[0] not in _SEPARATORS + _BLANKS:
        raise argument_error("unknown_command", f"{text.split()[0]!r}")
    word = m.group(0).upper()
    if word not in SPECS:
        raise argument_error("unknown_command", f"{m.group(0)!r}")
    fields = _SEPARATOR.split(rest)[1:]  # rest is empty or starts with a separator
    if fields and fields[-1] == "":  # a trailing ',' or '/' is ignored
        fields.pop()
    spec = SPECS[word]
    if not spec.required <= len(fields) <= len(spec.args):
        raise argument_error("bad_argument_count", f"{word} takes {spec.required}..{len(spec.args)}")
    for f in fields:
        if not _NUMBER.fullmatch(f):
            raise argument_error("not_a_number", f"{f!r}")
    values = [int(f) for f in fields]
    values += spec.defaults[len(values) - spec.required:len(spec.args) - spec.required]
    _check_ranges(word, values)
    return Command(word, tuple(values))


# ---- replies -------------------------------------------------------------------------------------

def _dump(obj) -> str:
    return json.dumps(obj, separators=(",", ":"))


def format_reply(word: str, *values, stopped=False) -> str:
    """The firmware's reply JSON for word from its values (tests/protocol/vectors.tsv "format")."""
    w = word.upper()
    if w == "US":
        sensor, readings = values
        return _dump({"us": sensor, "mm": list(readings)})
    if w == "MOVE":
        asked, done, ms = values
        return _dump({"move": asked, "done": done, "ms": ms, **({"stopped": True} if stopped else {})})
    if w == "SERVO":
        return _dump({"servo": values[0], "us": values[1]})
    if w == "IMU":
        keys = ("ax_mg", "ay_mg", "az_mg", "gx_cdps", "gy_cdps", "gz_cdps", "temp_cC", "yaw_cdeg")
        return _dump(dict(zip(keys, values)))
    if w == "STOP":
        return _dump({"stop": True, "was": values[0]})
    if w == "CONSOLE":
        return _dump({"console": values[0], "active": values[1]})
    if w == "STATUS":
        return _dump(values[0])
    raise ValueError(f"no reply format for {word!r}")


def error_reply(name: str) -> str:
    return _dump({"err": ERROR_BY_NAME[name], "name": name})


_SHAPES = {
    "US": {"us": int, "mm": list},
    "MOVE": {"move": int, "done": int, "ms": int},
    "IMU": {k: int for k in ("ax_mg", "ay_mg", "az_mg", "gx_cdps", "gy_cdps", "gz_cdps", "temp_cC")},
    "STATUS": {"fw": str},
    "STOP": {"stop": bool},
    "SERVO": {"servo": int, "us": int},
    "CONSOLE": {"console": int, "active": int},
}


def decode_reply(text, cmd: Command | None = None) -> dict:
    """Decode one reply (leading keep-alive spaces allowed); raises the mapped FirmwareError for an error
    reply and ProtocolError for anything that is not the expected JSON object."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise ProtocolError(f"reply is not JSON: {text.strip()[:80]!r}", command=cmd) from e
    if not isinstance(obj, dict):
        raise ProtocolError(f"reply is not a JSON object: {text.strip()[:80]!r}", command=cmd)
    if is_error_reply(obj):
        if not isinstance(obj["err"], int):
            raise ProtocolError(f"error reply without a numeric code: {obj!r}", command=cmd)
        raise firmware_error(obj["err"], obj.get("name"), command=cmd)
    if cmd is not None:
        for key, typ in _SHAPES[cmd.word].items():
            if not isinstance(obj.get(key), typ) or (typ is int and isinstance(obj.get(key), bool)):
                raise ProtocolError(f"{cmd.word} reply lacks {key!r} ({typ.__name__}): {obj!r}", command=cmd)
        if cmd.word == "US":
            if obj["us"] != cmd.args[0] or len(obj["mm"]) != cmd.args[1] or not all(
                    v is None or (isinstance(v, int) and not isinstance(v, bool)) for v in obj["mm"]):
                raise ProtocolError(f"US reply does not match {cmd.line}: {obj!r}", command=cmd)
    return obj


def is_error_reply(obj: dict) -> bool:
    """An error reply starts with "err" (STATUS also has an "err" field: the last error, later in the object)."""
    return bool(obj) and next(iter(obj)) == "err"


def reply_kind(obj: dict) -> str:
    """The command word a reply belongs to, by its first key ('' for an error reply or an unknown object);
    the first key, because later keys repeat ("us" in a SERVO reply, "err" in STATUS)."""
    first = next(iter(obj), None)
    return next((word for word, spec in SPECS.items() if spec.reply_key == first), "")
