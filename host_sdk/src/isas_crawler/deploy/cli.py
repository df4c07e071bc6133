"""`crawler provision` and `crawler flash`."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

from . import commands


def _run(cmds, dry_run: bool, timeout: float) -> int:
    if dry_run:
        print(commands.render(cmds))
        return 0
    for cmd in cmds:
        print("$ " + commands.render([cmd]), flush=True)
        try:
            rc = subprocess.run(cmd, timeout=timeout).returncode
        except FileNotFoundError:
            print(f"crawler: {cmd[0]} not found", file=sys.stderr)
            return 2
        except subprocess.TimeoutExpired:
            print(f"crawler: {cmd[0]} did not finish within {timeout:.0f} s", file=sys.stderr)
            return 3
        if rc != 0:
            print(f"crawler: {cmd[0]} exited with {rc}", file=sys.stderr)
            return rc
    return 0


def cmd_provision(args) -> int:
    try:
        cmds = commands.provision_commands(args.host, rest=args.rest, password=args.password)
    except ValueError as e:
        print(f"crawler provision: {e}", file=sys.stderr)
        return 2
    return _run(cmds, args.dry_run, args.timeout)


def cmd_flash(args) -> int:
    pio = shutil.which("pio", path=os.path.dirname(sys.executable)) or "pio"
    try:
        cmds = commands.flash_commands(host=args.host, port=args.port, pio=pio)
    except ValueError as e:
        print(f"crawler flash: {e}", file=sys.stderr)
        return 2
    return _run(cmds, args.dry_run, args.timeout)


def register(sub) -> None:
    p = sub.add_parser("provision", help="configure the Yún's Linux side over SSH (REST settings)",
                       description="Copy openwrt/'s first-boot defaults to the Yún, run them, and set the REST "
                                   "API open or password-protected. See openwrt/README.md.")
    p.add_argument("--host", required=True, help="the Yún, e.g. arduino.local")
    p.add_argument("--rest", choices=("open", "password"), help="REST API without or with the password")
    p.add_argument("--password", help="new REST password (stored as its SHA-256, like the Yún's web panel)")
    p.add_argument("--dry-run", action="store_true", help="print the commands instead of running them")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per command (default 60)")
    p.set_defaults(func=cmd_provision)

    p = sub.add_parser("flash", help="build and flash the firmware over Wi-Fi or USB",
                       description="Build the firmware (pio run -e yun_debian), then flash it: over USB with "
                                   "avrdude (avr109, after the 1200-baud touch) or over Wi-Fi through the Yún's "
                                   "own run-avrdude.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--host", help="flash over Wi-Fi through the Yún's Linux side (SSH)")
    where.add_argument("--port", help="flash over USB, e.g. /dev/ttyACM0")
    p.add_argument("--dry-run", action="store_true", help="print the commands instead of running them")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds per command (default 300)")
    p.set_defaults(func=cmd_flash)
