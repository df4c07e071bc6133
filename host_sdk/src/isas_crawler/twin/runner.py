"""Twin: the rig running the firmware ELF, the emulated Yún Linux side in front of it, and the world, as one unit.

    with Twin("scenes/table.json", speed=1.0, seed=0) as twin:
        requests.get(twin.url + "/arduino/status", auth=("root", "arduino"))

Start order: the Yún's sandbox root (yunroot.py) → rig (pty) → login shell on the pty (the firmware types
run-bridge into it) → REST front → world → the MCU service for the Yún's tools → sshd (ssh_port) and the USB port
(usb); ready once the REST front answers STATUS with 200 through the whole chain. stop() undoes it in reverse and
leaves no process, thread or socket behind.
"""

import base64
import http.client
import logging
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

from .. import limits
from ..deploy.image import load_hex
from .bridge import BridgeDaemon
from .mcu import McuService
from .rest import RestFront
from .rig import Rig, RigError
from .shell import LoginShell
from .uci import load_rest_config, password_hash
from .yunroot import YunRoot

log = logging.getLogger("isas_crawler.twin")

BRIDGE_PORT = limits.BRIDGE_PORT  # the firmware's BridgeServer port
START_TIMEOUT_S = 30.0
BOOT_S = 0.5                    # simulated time the firmware gets after a reset before its console is used


class TwinError(RuntimeError):
    """The twin could not start (missing ELF or rig, firmware link not coming up) or failed while running."""


def free_port():
    """A TCP port on 127.0.0.1 free right now (the kernel's choice)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _load_scene(scene):
    from .. import sim
    if scene is None:
        scene = sim.default_scene_path()
    if isinstance(scene, (str, os.PathLike)):
        path = Path(scene)
        if not path.is_file():
            raise TwinError(f"scene file {path} not found")
        return sim.load_scene(path)
    return scene


class Twin:
    """The digital twin as a context manager; `.url` (REST base), `.rig`, `.world`, `.shell`, `.rest`.

    password: the Yún's root password for this run (None: the hash in openwrt/etc/config/arduino).
    secure: override secure_rest_api (None: as configured). speed: rig pacing (1 = wall clock, 0 = free).
    eeprom_hex: EEPROM preload (rig --eeprom-hex). to_console() switches the firmware to its Serial1 console.
    ssh_port: run sshd on 127.0.0.1 (0: a free port; None: no SSH), root's password is `password` ('arduino'
    unless given). usb: offer `.usb_port`, a pty that takes AVR109 uploads after the 1200-baud touch (usb.py).
    """

    def __init__(self, scene=None, firmware=None, password=None, speed=1.0, seed=0, port=0, rig_binary=None,
                 rest_config=None, secure=None, motion_noise=None, sonar_noise_mm=0.0, eeprom_hex=None, physics=None,
                 start_timeout=START_TIMEOUT_S, log_dir=None, ssh_port=None, usb=False):
        self.scene_arg = scene
        self.firmware = firmware
        self.rig_binary = rig_binary
        self.speed = speed
        self.seed = seed
        self.port = port
        self.sonar_noise_mm = sonar_noise_mm
        self.physics = physics  # physics.Physics of the world (None: the physical one; Physics.ideal(): before)
        self.motion_noise = motion_noise
        self.eeprom_hex = eeprom_hex
        self.start_timeout = start_timeout
        config = load_rest_config(rest_config)
        if password is not None:
            config = config.with_password(password)
        if secure is not None:
            config = config.with_security(secure)
        self._initial_config = config
        self._config_changed = password is not None or secure is not None or rest_config is not None
        # NOTE: without a password given, the stored hash itself is one (LuCI takes the 64-hex hash as a password)
        self.root_password = password if password is not None else "arduino"
        if password is None:
            password = "arduino" if config.password_sha256 == password_hash("arduino") else config.password_sha256
        self.password = password
        self.ssh_port = ssh_port
        self.usb = usb
        self.yun = self.mcu = self.sshd = self.usb_port = None
        self.json_port = None
        self._own_log_dir = log_dir is None
        self.log_dir = Path(log_dir) if log_dir else None
        self.rig = self.shell = self.rest = self.world = None
        self.bridge_port = None
        self.pty = None
        self._fd = None

    # --- lifecycle
    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        try:
            self._start()
        except BaseException:
            self.stop()
            raise
        return self

    def _sketch_time(self):
        """Seconds of the sketch's (simulated) time: what the REST front's timeouts count, as on the robot."""
        return self.rig.time_us() * 1e-6

    def _start(self):
        if self.log_dir is None:
            self.log_dir = Path(tempfile.mkdtemp(prefix="isas-twin-"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.yun = YunRoot(self.log_dir / "yun").build(
            self._initial_config.to_uci() if self._config_changed else None, self.root_password)
        scene = _load_scene(self.scene_arg)
        self.rig = Rig(self.firmware, self.rig_binary, speed=self.speed, seed=self.seed,
                       eeprom_hex=self.eeprom_hex,
                       stderr_path=self.log_dir / "rig.log")
        try:
            self.rig.start()
        except RigError as exc:
            raise TwinError(str(exc)) from exc
        self.rig.set_noise(self.sonar_noise_mm)
        self.pty = self.rig.pty
        from .world import World, DEFAULT_MOTION_NOISE, poll_period
        noise = DEFAULT_MOTION_NOISE if self.motion_noise is None else self.motion_noise
        self.world = World(scene, self.rig, seed=self.seed, motion_noise=noise, physics=self.physics,
                           poll_s=poll_period(self.speed)).start()
        self._fd = os.open(self.pty, os.O_RDWR | os.O_NOCTTY)
        self.bridge_port = free_port()
        self.json_port = free_port()
        port_map = {BRIDGE_PORT: self.bridge_port}
        self.shell = LoginShell(self._fd, daemon_factory=lambda fd: BridgeDaemon(
            fd, port_map=port_map, bind_timeout=1.0, any_port_fallback=True, json_port=self.json_port))
        self.shell.start()
        self.rest = RestFront(self._listening_port, self.yun.rest_config, port=self.port,
                              before_call=self.world.before_command, data_port=self.json_port,
                              clock=self._sketch_time).start()
        self.mcu = McuService(self.yun.socket_path, {
            "flash": self._tool_flash, "merge": self._tool_merge,
            "kill-bridge": self._tool_kill_bridge, "reset": self._tool_reset}).start()
        self.wait_ready(self.start_timeout)
        if self.ssh_port is not None:
            from .sshd import SshServer, SshError
            os.chmod(self.log_dir, 0o711)    # NOTE: an unprivileged sshd must reach the sandbox root inside
            try:
                self.sshd = SshServer(self.yun, self.log_dir / "ssh", self.ssh_port).start()
            except SshError as exc:
                raise TwinError(str(exc)) from None
        if self.usb:
            from .usb import UsbPort
            self.usb_port = UsbPort(self).start()

    def stop(self):
        """Stop everything that was started, in reverse order; safe to call twice."""
        errors = []
        for name in ("usb_port", "sshd", "mcu", "world", "rest", "shell"):
            part = getattr(self, name)
            if part is not None:
                try:
                    part.stop()
                except Exception as exc:
                    errors.append(f"{name}: {exc}")
                setattr(self, name, None)
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self.rig is not None:
            self.rig.stop()
            self.rig = None
        if self._own_log_dir and self.log_dir is not None and not errors:
            shutil.rmtree(self.log_dir, ignore_errors=True)
            self.log_dir = None
            self.yun = None
        if errors:
            raise TwinError("twin stopped with errors: " + "; ".join(errors))

    def _listening_port(self):
        """Where the sketch's server listens now: the mapped port, unless it was taken and the daemon moved."""
        shell = self.shell
        daemon = shell.daemon if shell is not None else None
        port = daemon.listen_port if daemon is not None else None
        return port if port is not None else self.bridge_port

    # --- access
    @property
    def rest_config(self):
        """The REST settings in force now: the sandbox's /etc/config/arduino once started (uci may change it)."""
        return self.yun.rest_config() if self.yun is not None else self._initial_config

    @property
    def url(self):
        """REST base URL for Crawler.connect; commands live under url + '/arduino/'."""
        if self.rest is None:
            raise TwinError("the twin has no REST front (not started, or console mode)")
        return self.rest.url

    @property
    def auth(self):
        """(user, password) for HTTP Basic as the REST config wants it, or None when REST is open."""
        return ("root", self.password) if self.rest_config.secure_rest_api else None

    def get(self, command, timeout=10.0):
        """(status, body text) of GET /arduino/<command> with the twin's credentials (plain http.client)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.rest.port, timeout=timeout)
        headers = {}
        if self.auth:
            token = base64.b64encode(f"{self.auth[0]}:{self.auth[1]}".encode()).decode()
            headers["Authorization"] = "Basic " + token
        try:
            conn.request("GET", "/arduino/" + command, headers=headers)
            response = conn.getresponse()
            return response.status, response.read().decode("utf-8", "replace")
        finally:
            conn.close()

    def to_console(self, timeout=10.0):
        """Switch the firmware to its line console on Serial1 the way a user would: `CONSOLE,1` over REST (kept in
        EEPROM), then a reset. The Linux side lets go of the pty, which `.pty` then names for a serial client."""
        status, body = self.get("console/1")
        if status != 200:
            raise TwinError(f"CONSOLE,1 refused: HTTP {status} {body}")
        self.rest.stop()
        self.rest = None
        self.shell.stop()
        self.shell = None
        os.close(self._fd)
        self._fd = None
        self.rig.reset()
        # NOTE: bytes sent while the AVR boots meet a USART not yet set to its baud rate and are lost, as on the
        # robot; wait until the firmware has run for BOOT_S of simulated time before handing the port out.
        deadline = time.monotonic() + timeout
        booted = self.rig.time_us() + int(BOOT_S * 1e6)
        while self.rig.time_us() < booted:
            if time.monotonic() > deadline:
                raise TwinError(f"firmware did not run {BOOT_S} s of simulated time within {timeout} s after reset")
            time.sleep(0.05)
        return self.pty

    # --- the ATmega as the Yún's tools and its USB bootloader reach it (rig: flash_load, hold, release)
    def hold_mcu(self):
        """RESET held low (a bootloader or ISP programmer has the chip): the firmware stops, its Bridge with it."""
        self.rig.hold()

    def release_mcu(self):
        """RESET let go: the program in flash starts (and types run-bridge into the console, as on the Yún)."""
        self.rig.release()

    def read_flash(self):
        """The application section as the rig holds it (for a verify)."""
        return self.rig.flash_read()

    def write_flash(self, image):
        """Program `image` (deploy.image.Image) into the rig's flash, checked by the rig; RigError if refused."""
        path = self.log_dir / "flash-upload.hex"
        path.write_text(image.to_hex(), encoding="ascii")
        return self.rig.flash_load(path)

    def _tool_flash(self, path, out):
        """run-avrdude FILE: as the Yún's (avrdude over the SPI lines, RESET held), with the image checked first."""
        out.out("avrdude: AVR device initialized and ready to accept instructions")
        out.out("avrdude: Device signature = 0x1e9587 (probably m32u4)")
        self.hold_mcu()
        try:
            try:
                host = self.yun.host_path(path)
                image = load_hex(host, name=path)
                self.write_flash_file(host)
            except (ValueError, RigError) as exc:        # ImageError is a ValueError
                out.err(f"avrdude: {exc}")
                out.err("avrdude: image refused; the flash is unchanged and the old firmware starts again")
                return 1
            out.out(f"avrdude: writing flash ({image.size} bytes): done")
            out.out(f"avrdude: {image.size} bytes of flash written")
            out.out(f"avrdude: verifying flash memory against {path}:")
            flash = self.read_flash()
            bad = [a + i for a, d in image.runs for i, b in enumerate(d) if flash[a + i] != b]
            if bad:
                out.err(f"avrdude: verification error, first mismatch at byte 0x{bad[0]:04x}")
                return 1
            out.out(f"avrdude: {image.size} bytes of flash verified")
            out.out("avrdude done.  Thank you.")
            return 0
        finally:
            self.release_mcu()

    def write_flash_file(self, host_path):
        """flash_load of a HEX file the sandbox holds (the rig reads and checks it itself)."""
        return self.rig.flash_load(host_path)

    def _tool_merge(self, path, out):
        try:
            load_hex(self.yun.host_path(path), name=path)
        except ValueError as exc:
            out.err(f"merge-sketch-with-bootloader.lua: {exc}")
            return 1
        return 0

    def _tool_kill_bridge(self, _argument, out):
        if self.shell is not None:
            self.shell.kill_bridge()
        return 0

    def _tool_reset(self, _argument, out):
        self.rig.reset()
        return 0

    def wait_ready(self, timeout=START_TIMEOUT_S):
        """Block until STATUS answers 200 over REST (the firmware's link is up); TwinError after `timeout` s."""
        deadline = time.monotonic() + timeout
        last = "no answer"
        while time.monotonic() < deadline:
            if self.rig is None or not self.rig.running:
                raise TwinError(f"rig exited while waiting for the firmware's link; see {self.log_dir}/rig.log")
            try:
                status, body = self.get("status", timeout=max(0.5, min(6.0, deadline - time.monotonic())))
                if status == 200:
                    return body
                last = f"HTTP {status} {body[:120]!r}"
            except (OSError, http.client.HTTPException) as exc:
                last = repr(exc)
            time.sleep(0.1)
        exits = self.shell.bridge_exits if self.shell else []
        raise TwinError(f"firmware link not up within {timeout} s (last: {last}; bridge runs: {exits}; "
                        f"shell saw: {list(self.shell.transcript)[-5:] if self.shell else []})")

