"""The shell commands that provision the Yún's Linux side and flash the firmware.

Built as argument lists (never through a shell on this side) so `--dry-run` prints exactly what would run.
The Yún's side uses its stock tools: `uci`, `merge-sketch-with-bootloader.lua`, `kill-bridge`, `run-avrdude`.
"""
from __future__ import annotations

import hashlib
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[4]
OPENWRT = ROOT / "openwrt"
UCI_DEFAULTS = OPENWRT / "etc" / "uci-defaults" / "90-isas-crawler"
HEX = ROOT / ".pio" / "build" / "yun_debian" / "firmware.hex"
SSH_OPTS = ["-o", "ConnectTimeout=10", "-o", "BatchMode=yes"]


def password_hash(password: str) -> str:
    """What /etc/config/arduino keeps as `password`: the SHA-256 hex of the root password."""
    return hashlib.sha256(password.encode()).hexdigest()


def provision_commands(host: str, rest: str | None = None, password: str | None = None,
                       user: str = "root") -> list[list[str]]:
    """scp the first-boot defaults, run them, then apply the REST choices asked for."""
    if rest not in (None, "open", "password"):
        raise ValueError(f"rest must be 'open' or 'password', not {rest!r}")
    target = f"{user}@{host}"
    remote_script = "/tmp/90-isas-crawler"
    uci = [f"sh {remote_script}"]
    if rest is not None:
        uci.append(f"uci set arduino.@arduino[0].secure_rest_api={'false' if rest == 'open' else 'true'}")
    if password is not None:
        uci.append(f"uci set arduino.@arduino[0].password={password_hash(password)}")
    uci += ["uci commit arduino", f"rm -f {remote_script}"]
    return [["scp", *SSH_OPTS, str(UCI_DEFAULTS), f"{target}:{remote_script}"],
            ["ssh", *SSH_OPTS, target, " && ".join(uci)]]


def flash_commands(host: str | None = None, port: str | None = None, hex_path: Path = HEX,
                   pio: str = "pio", user: str = "root") -> list[list[str]]:
    """Build, then flash over USB (avr109 after the 1200-baud touch) or over Wi-Fi (the Yún's run-avrdude)."""
    if (host is None) == (port is None):
        raise ValueError("give exactly one of --host (Wi-Fi, via the Yún's Linux side) or --port (USB)")
    build = [pio, "run", "-e", "yun_debian"]
    if port is not None:
        return [build, [pio, "run", "-e", "yun_debian", "-t", "upload", "--upload-port", port]]
    target = f"{user}@{host}"
    remote = "/tmp/sketch.hex"
    flash = " && ".join([f"merge-sketch-with-bootloader.lua {remote}", "kill-bridge",
                         f"run-avrdude {remote}"])
    return [build, ["scp", *SSH_OPTS, str(hex_path), f"{target}:{remote}"], ["ssh", *SSH_OPTS, target, flash]]


def render(commands: list[list[str]]) -> str:
    return "\n".join(shlex.join(c) for c in commands)
