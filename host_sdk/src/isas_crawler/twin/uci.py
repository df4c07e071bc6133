"""The REST settings from the project's UCI file openwrt/etc/config/arduino (the same file the Yún gets)."""

import hashlib
import shlex
from dataclasses import dataclass
from pathlib import Path

DEFAULT_PATH = Path(__file__).resolve().parents[4] / "openwrt" / "etc" / "config" / "arduino"


class UciError(ValueError):
    """The UCI file is missing or malformed."""


def parse_uci(text, source="<uci>"):
    """Sections of a UCI file as a list of (type, name, {option: value or [values]})."""
    sections = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        try:
            words = shlex.split(line, comments=True)
        except ValueError as exc:
            raise UciError(f"{source}:{number}: {exc}") from None
        if not words:
            continue
        keyword = words[0]
        if keyword == "config" and len(words) in (2, 3):
            sections.append((words[1], words[2] if len(words) == 3 else None, {}))
        elif keyword in ("option", "list") and len(words) == 3:
            if not sections:
                raise UciError(f"{source}:{number}: {keyword} outside a config section")
            options = sections[-1][2]
            if keyword == "option":
                options[words[1]] = words[2]
            else:
                options.setdefault(words[1], [])
                if not isinstance(options[words[1]], list):
                    raise UciError(f"{source}:{number}: list {words[1]} was an option")
                options[words[1]].append(words[2])
        else:
            raise UciError(f"{source}:{number}: cannot read {line!r}")
    return sections


def password_hash(password):
    """What /etc/config/arduino stores for a root password: its SHA-256 in lower-case hex."""
    return hashlib.sha256(password.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class RestConfig:
    secure_rest_api: bool
    password_sha256: str
    socket_timeout: float

    def with_password(self, password):
        """The same settings with another root password (what provisioning writes)."""
        return RestConfig(self.secure_rest_api, password_hash(password), self.socket_timeout)

    def with_security(self, secure):
        return RestConfig(bool(secure), self.password_sha256, self.socket_timeout)


def load_rest_config(path=None):
    """RestConfig from the first `arduino` section, with LuCI's defaults for missing options."""
    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UciError(f"cannot read REST config {path}: {exc.strerror}") from None
    for kind, _, options in parse_uci(text, str(path)):
        if kind != "arduino":
            continue
        secure = options.get("secure_rest_api", "true")
        if secure not in ("true", "false", "1", "0"):
            raise UciError(f"{path}: secure_rest_api is {secure!r}, not true or false")
        digest = str(options.get("password", "")).lower()
        if secure in ("true", "1") and (len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest)):
            raise UciError(f"{path}: password must be 64 hex digits (sha256 of the root password)")
        try:
            timeout = float(options.get("socket_timeout", "5"))
        except ValueError:
            raise UciError(f"{path}: socket_timeout {options['socket_timeout']!r} is not a number") from None
        if not 0 < timeout <= 3600:
            raise UciError(f"{path}: socket_timeout {timeout} s outside (0, 3600]")
        return RestConfig(secure in ("true", "1"), digest, timeout)
    raise UciError(f"{path}: no 'config arduino' section")
