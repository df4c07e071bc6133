"""`crawler provision` and `crawler flash`: set up the Yún's Linux side and flash the ATmega, then check it worked.

    crawler provision --host H [--ssh-port N] [--password PW] [--rest open|password] [--new-password PW] [--dry-run]
    crawler flash --host H [--ssh-port N] [--password PW] [--hex FILE] [--dry-run]      (over Wi-Fi: run-avrdude)
    crawler flash --port DEV [--hex FILE] [--dry-run]                                   (over USB: avr109)

Exit status: 0 done and verified; 2 bad arguments or a refused image (nothing was copied); 3 host unreachable;
4 login refused; 5 not a Yún with the expected tools; 6 a remote step failed (what was applied is printed);
7 done, but the check afterwards failed.
"""
from __future__ import annotations

import base64
import http.client
import json
import os
import shutil
import subprocess
import sys
import time
import urllib.parse

from ..checkout import REPO_ROOT
from . import commands
from .image import APP_SECTION_BYTES, ImageError, load_hex
from .ssh import DeployError, NotAYun, NotVerified, Remote, RemoteFailed, exit_statuses, render

VERIFY_TIMEOUT_S = 60.0      # a flashed firmware boots, starts its Bridge (seconds) and answers REST
USB_BAUD = 57600             # Caterina's AVR109 port (any baud works over USB)
BOOTLOADER_WAIT_S = 8.0      # how long Caterina waits for an upload after the 1200-baud touch


def _say(text):
    print(text, flush=True)


def _remote(args) -> Remote:
    return Remote(args.host, args.ssh_port, args.password, known_hosts=args.known_hosts,
                  connect_timeout=args.connect_timeout)


def _rest_base(args):
    return (args.rest_url or f"http://{args.host}").rstrip("/")


def rest_get(base, path, auth=None, timeout=10.0):
    """(status, body text) of GET base+path, auth = (user, password) or None; OSError when nothing answers."""
    url = urllib.parse.urlsplit(base)
    conn_class = http.client.HTTPSConnection if url.scheme == "https" else http.client.HTTPConnection
    conn = conn_class(url.hostname, url.port, timeout=timeout)
    headers = {}
    if auth is not None:
        headers["Authorization"] = "Basic " + base64.b64encode(f"{auth[0]}:{auth[1]}".encode()).decode()
    try:
        conn.request("GET", url.path + path, headers=headers)
        response = conn.getresponse()
        return response.status, response.read().decode("utf-8", "replace")
    finally:
        conn.close()


def _require_tools(remote, tools, files=(), timeout=30.0):
    out = remote.run(commands.check_tools(tools, files), timeout=timeout).stdout
    missing = [line.split(" ", 1)[1] for line in out.splitlines() if line.startswith("missing ")]
    if missing:
        raise NotAYun(f"{remote.host} lacks {', '.join(missing)}: not a Yún with its stock OpenWrt-Yún tools "
                      f"(nothing was changed)")


# --- provision
def cmd_provision(args) -> int:
    try:
        script = commands.provision_script(args.rest, args.new_password)
    except ValueError as exc:
        print(f"crawler provision: {exc}", file=sys.stderr)
        return 2
    remote = _remote(args)
    if args.dry_run:
        _say(render([remote.scp_command(commands.UCI_DEFAULTS, commands.REMOTE_DEFAULTS),
                     remote.ssh_command(script)]))
        return 0
    try:
        remote.check_reachable()
        _require_tools(remote, commands.PROVISION_TOOLS, ["/etc/config/arduino"])
        _say(f"copying {commands.UCI_DEFAULTS.name} to {args.host}:{commands.REMOTE_DEFAULTS}")
        remote.copy(commands.UCI_DEFAULTS, commands.REMOTE_DEFAULTS, timeout=args.timeout)
        try:
            done = remote.run(script, timeout=args.timeout)
        except RemoteFailed as exc:
            raise RemoteFailed(f"{exc}\nnothing applied: the uci changes were reverted") from None
        secure, digest = (done.stdout.split() + ["", ""])[:2]
        _say(f"uci: secure_rest_api={secure} password={digest[:12]}… (committed)")
        _verify_rest(args, secure == "true", args.new_password)
    except DeployError as exc:
        print(f"crawler provision: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


def _verify_rest(args, secure, new_password):
    """REST answers as configured: open → no 401/403; password → 401 without, 403 wrong, neither with the right one."""
    base = _rest_base(args)
    status = base + "/arduino/status"
    try:
        plain, _ = rest_get(base, "/arduino/status")
        if not secure:
            if plain in (401, 403):
                raise NotVerified(f"{status} still asks for a password (HTTP {plain}) although REST was opened")
            _say(f"check: {status} without a password: HTTP {plain} (REST open)")
            return
        wrong, _ = rest_get(base, "/arduino/status", ("root", "not-" + (new_password or "the-password")))
        if plain != 401 or wrong != 403:
            raise NotVerified(f"{status}: HTTP {plain} without a password and {wrong} with a wrong one "
                              f"(want 401 and 403)")
        msg = f"check: {status}: HTTP 401 without a password, 403 with a wrong one"
        if new_password is not None:
            right, _ = rest_get(base, "/arduino/status", ("root", new_password))
            if right in (401, 403):
                raise NotVerified(f"{status} refuses the new password (HTTP {right})")
            msg += f", {right} with the new one"
        _say(msg)
    except OSError as exc:
        raise NotVerified(f"REST at {base} does not answer ({exc}); the settings were applied; check the Yún's "
                          f"web server, or give --rest-url") from None


# --- flash
def _build(args):
    pio = shutil.which("pio", path=os.path.dirname(sys.executable)) or "pio"
    cmd = [pio, "run", "-e", "yun_debian"]
    _say("$ " + render([cmd]))
    try:
        done = subprocess.run(cmd, cwd=REPO_ROOT, timeout=args.timeout)
    except FileNotFoundError:
        raise DeployError("pio not found: run `make bootstrap` (or give --hex FILE)") from None
    if done.returncode != 0:
        raise DeployError(f"the firmware build failed (exit {done.returncode})")
    return commands.HEX


def cmd_flash(args) -> int:
    if (args.host is None) == (args.port is None):
        print("crawler flash: give exactly one of --host (Wi-Fi) or --port (USB)", file=sys.stderr)
        return 2
    hex_path = args.hex or commands.HEX
    if args.dry_run:
        steps = [] if args.hex else [["pio", "run", "-e", "yun_debian"]]
        if args.host:
            remote = _remote(args)
            steps += [remote.scp_command(hex_path, commands.REMOTE_HEX), remote.ssh_command(commands.flash_script())]
        else:
            steps += [usb_command(args.port, hex_path)]
        _say(render(steps))
        return 0
    try:
        if not args.hex:
            hex_path = _build(args)
        try:
            image = load_hex(hex_path)
        except ImageError as exc:
            print(f"crawler flash: refused, nothing was copied: {exc}", file=sys.stderr)
            return 2
        version = commands.firmware_version(image.flat())
        _say(f"image {hex_path}: {image.size} B of flash (application section: {APP_SECTION_BYTES} B)"
             + (f", firmware {version}" if version else ", not this project's firmware"))
        if args.port:
            _flash_usb(args, hex_path)
        else:
            _flash_wifi(args, hex_path)
        if args.host or args.rest_url:
            _verify_firmware(args, version)
    except DeployError as exc:
        print(f"crawler flash: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


def _flash_wifi(args, hex_path):
    remote = _remote(args)
    remote.check_reachable()
    _require_tools(remote, commands.FLASH_TOOLS)
    _say(f"copying {hex_path} to {args.host}:{commands.REMOTE_HEX}")
    remote.copy(hex_path, commands.REMOTE_HEX, timeout=args.timeout)
    _say("$ " + commands.flash_script())
    done = remote.run(commands.flash_script(), timeout=args.timeout, check=False)
    for line in (done.stdout + done.stderr).splitlines():
        _say("  " + line)
    if done.returncode != 0:
        raise RemoteFailed(f"flashing failed on {args.host} (exit {done.returncode}); see the output above. "
                           f"run-avrdude resets the ATmega either way: a refused image leaves the old firmware "
                           f"running; a write that failed half-way leaves no usable one (flash again)")


def usb_command(port, hex_path):
    return ["avrdude", "-p", "atmega32u4", "-c", "avr109", "-P", port, "-b", str(USB_BAUD), "-D",
            "-U", f"flash:w:{hex_path}:i"]


def _flash_usb(args, hex_path):
    """The 1200-baud touch, then avrdude (avr109) while the bootloader listens; avrdude verifies what it wrote."""
    import serial                                      # pyserial: lazily, a REST-only user needs none
    before = set(_serial_ports())
    try:
        serial.Serial(args.port, 1200).close()        # open at 1200 baud and close: DTR drops (HUPCL)
    except (serial.SerialException, OSError) as exc:
        raise DeployError(f"cannot open {args.port}: {exc}") from None
    port = _wait_for_bootloader(args.port, before)
    cmd = usb_command(port, hex_path)
    _say("$ " + render([cmd]))
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
    except FileNotFoundError:
        raise DeployError("avrdude not found; install Debian's avrdude (tools/bootstrap does)") from None
    except subprocess.TimeoutExpired:
        raise RemoteFailed(f"avrdude did not finish within {args.timeout:.0f} s") from None
    for line in done.stderr.splitlines():
        if line.strip():
            _say("  " + line)
    if done.returncode != 0:
        raise RemoteFailed(f"avrdude failed (exit {done.returncode}); the bootloader keeps the old firmware "
                           f"unless it was already overwritten: flash again")


def _serial_ports():
    from serial.tools import list_ports
    return [p.device for p in list_ports.comports()]


def _wait_for_bootloader(port, before, timeout=BOOTLOADER_WAIT_S):
    """The bootloader's port: a new one (a real 32U4 re-enumerates), else the same path once it is back."""
    deadline = time.monotonic() + timeout
    time.sleep(0.5)
    while time.monotonic() < deadline:
        new = sorted(set(_serial_ports()) - before)
        if new:
            return new[0]
        if os.path.exists(port):
            return port
        time.sleep(0.1)
    raise DeployError(f"no bootloader port appeared within {timeout:.0f} s after the 1200-baud touch on {port}")


def _verify_firmware(args, version):
    """The new firmware answers STATUS over REST (with its version, when the image says which)."""
    base = _rest_base(args)
    auth = ("root", args.rest_password or args.password or "arduino")
    deadline = time.monotonic() + VERIFY_TIMEOUT_S
    last = "no answer"
    while time.monotonic() < deadline:
        try:
            status, body = rest_get(base, "/arduino/status", auth, timeout=10.0)
        except OSError as exc:
            status, body = None, str(exc)
        if status == 200:
            try:
                fw = json.loads(body).get("fw")
            except (ValueError, AttributeError):
                fw = None
            if version is None:
                _say(f"check: the sketch answers REST again (HTTP 200): {body.strip()[:80]}")
                return
            if fw == version:
                _say(f"check: firmware {fw} answers STATUS: {body.strip()[:100]}")
                return
            last = f"STATUS says fw {fw!r}, not {version!r}"
        elif status is not None:
            last = f"HTTP {status} {body.strip()[:80]}"
            if status in (401, 403):
                raise NotVerified(f"REST refuses the password (HTTP {status}): give --rest-password")
        else:
            last = body
        time.sleep(0.5)
    raise NotVerified(f"the new firmware did not answer within {VERIFY_TIMEOUT_S:.0f} s ({last})")


def _common(p):
    p.add_argument("--ssh-port", type=int, default=22, metavar="N", help="the Yún's SSH port (default 22)")
    p.add_argument("--password", metavar="PW",
                   help="root's password to log in (a fresh Yún: arduino); without it, your SSH keys")
    p.add_argument("--known-hosts", metavar="FILE", help="ssh's known_hosts file (default: ssh's own)")
    p.add_argument("--rest-url", metavar="URL", help="where the Yún's REST API answers (default http://HOST)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the Yún to answer (default 10)")
    p.add_argument("--dry-run", action="store_true", help="print the commands instead of running them")


def register(sub) -> None:
    p = sub.add_parser("provision", help="configure the Yún's Linux side over SSH (REST settings), then check REST",
                       description="Copy openwrt/'s first-boot defaults to the Yún, run them, set the REST API "
                                   "open or password-protected, and check REST answers so. See openwrt/README.md.",
                       epilog=exit_statuses())
    p.add_argument("--host", required=True, help="the Yún, e.g. arduino.local")
    _common(p)
    p.add_argument("--rest", choices=("open", "password"), help="REST API without or with the password")
    p.add_argument("--new-password", metavar="PW",
                   help="the REST password to set (stored as its SHA-256, like the Yún's web panel)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per remote step (default 60)")
    p.set_defaults(func=cmd_provision)

    p = sub.add_parser("flash", help="build and flash the firmware over Wi-Fi or USB, then check it answers",
                       description="Build the firmware (pio run -e yun_debian) unless --hex is given, refuse an "
                                   f"image that is not Intel HEX or over {APP_SECTION_BYTES:,} B, flash it over Wi-Fi (the Yún's "
                                   "run-avrdude) or USB (avrdude avr109 after the 1200-baud touch), then check "
                                   "that the new firmware answers STATUS over REST.",
                       epilog=exit_statuses())
    where = p.add_mutually_exclusive_group()
    where.add_argument("--host", help="flash over Wi-Fi through the Yún's Linux side (SSH)")
    where.add_argument("--port", help="flash over USB, e.g. /dev/ttyACM0")
    _common(p)
    p.add_argument("--hex", metavar="FILE", help="flash this Intel HEX image instead of building the project's")
    p.add_argument("--rest-password", metavar="PW", help="REST password for the check (default: --password)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds per step (default 300)")
    p.set_defaults(func=cmd_flash)
