"""The Yún's USB port for uploads, as a pty: the 1200-baud touch, then a Caterina-like AVR109 bootloader for 8 s.

    with Twin(usb=True) as twin:
        avrdude -p atmega32u4 -c avr109 -P <twin.usb_port.path> -b 57600 -D -U flash:w:firmware.hex:i

What a host sees, and how it differs from a real 32U4 (docs/twin.md):
- Opening the port at 1200 baud and closing it (the "touch"; seen through inotify on the pty's device node and the
  baud rate the client left set) resets the AVR into the bootloader: the rig holds the AVR in reset, the firmware
  stops and its Bridge with it, and the pty speaks AVR109 until `E` (exit) or 8 s without a command. Then the flash
  written (if any) goes into the rig's flash with its checks, and the AVR starts again.
- A real 32U4 drops off USB and comes back as another device (often another /dev/ttyACMn); the pty keeps its path.
  Handles opened on the bootloader's port count as the vanished device's: their closing (avrdude restores the
  1200 baud it found as it closes) is no touch.
- Outside the bootloader the port carries nothing: the rig does not wire simavr's USB unit to a host (the
  firmware's CDC console and its touch are tested in tests/hil/test_hil_usb.py), so the twin sees the touch here.
- The bootloader section (0x7000 and up) is not writable, as on a Yún whose lock bits protect Caterina; writes
  there are ignored and logged. Reads of it give 0xFF (the twin holds no Caterina binary).
- Timing is wall-clock (the AVR is held in reset while the bootloader talks), not simulated time.
"""

import ctypes
import ctypes.util
import logging
import os
import select
import struct
import termios
import time

from ..deploy.image import APP_SECTION_BYTES, FLASH_BYTES, SIGNATURE, Image
from .service import ServiceThread

log = logging.getLogger("isas_crawler.twin.usb")

BOOT_TIMEOUT_S = 8.0          # Caterina's: leave the bootloader after 8 s without a command
PAGE = 128                    # SPM page of the 32U4 (Caterina's block size)
SOFTWARE_ID = b"CATERIN"
IN_OPEN, IN_CLOSE_WRITE, IN_CLOSE_NOWRITE = 0x20, 0x08, 0x10


class _Inotify:
    """inotify on one file (libc through ctypes): open and close events of a device node."""

    def __init__(self, path):
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        self.fd = libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), "inotify_init1 failed")
        if libc.inotify_add_watch(self.fd, path.encode(), IN_OPEN | IN_CLOSE_WRITE | IN_CLOSE_NOWRITE) < 0:
            os.close(self.fd)
            raise OSError(ctypes.get_errno(), f"inotify_add_watch {path} failed")

    def events(self):
        """Masks of the events queued now."""
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return []
        masks, offset = [], 0
        while offset + 16 <= len(data):
            _wd, mask, _cookie, length = struct.unpack_from("iIII", data, offset)
            masks.append(mask)
            offset += 16 + length
        return masks

    def close(self):
        os.close(self.fd)


class UsbPort(ServiceThread):
    """The pty for `twin` (a started Twin); `.path` is what avrdude's -P takes."""

    def __init__(self, twin):
        super().__init__("twin-usb")
        self.twin = twin
        self.master, slave = os.openpty()
        self.path = os.ttyname(slave)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~(termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN)
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.close(slave)               # NOTE: the path stays valid while we hold the master
        self.watch = _Inotify(self.path)
        self.in_bootloader = False
        self.sessions = []            # (pages written, exit reason) of each bootloader session, in order
        self._opened = 0              # slave opens not yet closed (from inotify)
        self._stale = 0               # of those, opened on the bootloader's "device", which is gone since
        self._reset_session()

    def start(self):
        self.start_thread()
        return self

    def stop(self):
        self.stop_thread()
        if self.in_bootloader:
            self._leave("twin stopped")
        self.watch.close()
        os.close(self.master)

    # --- the port
    def _baud(self):
        try:
            return termios.tcgetattr(self.master)[5]
        except termios.error:
            return None

    def _run(self):
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self.watch.fd], [], [], 0.05)
            if self.watch.fd in ready:
                for mask in self.watch.events():
                    if mask & IN_OPEN:
                        self._opened += 1
                    elif mask & (IN_CLOSE_WRITE | IN_CLOSE_NOWRITE):
                        self._opened = max(0, self._opened - 1)
                        if self._stale:
                            self._stale -= 1      # e.g. avrdude restoring 1200 baud as it closes: no touch
                        elif self._opened == 0 and self._baud() == termios.B1200:
                            self._touch()
            if self.master in ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:       # EIO: no client has the port open (a hang-up); do not spin on it
                    data = b""
                    time.sleep(0.02)
                if self.in_bootloader:
                    for byte in data:
                        self._feed(byte)
            if self.in_bootloader and time.monotonic() - self._last_command > BOOT_TIMEOUT_S:
                self._leave("timeout")

    def _write(self, data):
        try:
            os.write(self.master, bytes(data))
        except OSError as exc:
            log.info("usb: reply lost (%s)", exc)

    # --- the touch and the bootloader's life
    def _touch(self):
        if self.in_bootloader:
            self._last_command = time.monotonic()
            return
        log.info("usb: 1200-baud touch: the AVR resets into the bootloader")
        self.twin.hold_mcu()
        self._reset_session()
        self.in_bootloader = True

    def _reset_session(self):
        self._pending = bytearray()
        self._address = 0             # byte address (Caterina keeps CurrAddress in bytes)
        self._flash = None            # the flash as the bootloader sees it (read from the rig on first use)
        self._written = 0             # pages written since the last commit into the rig
        self._pages = 0
        self._last_command = time.monotonic()

    def _leave(self, reason):
        try:
            self._commit()
        except Exception as exc:          # the flash keeps what the rig last accepted
            log.error("usb: the upload could not be written into the rig's flash: %s", exc)
            reason += f", not written: {exc}"
        finally:
            self.in_bootloader = False
            self._stale = self._opened    # a real 32U4 re-enumerates: those handles belong to a vanished device
            self.sessions.append((self._pages, reason))
            log.info("usb: bootloader left (%s, %d pages written); the AVR starts", reason, self._pages)
            self.twin.release_mcu()

    def _flash_image(self):
        if self._flash is None:
            self._flash = bytearray(self.twin.read_flash()[:FLASH_BYTES].ljust(FLASH_BYTES, b"\xff"))
        return self._flash

    def _commit(self):
        """Write what the bootloader wrote into the rig's flash (checked by the rig), then read it back."""
        if not self._written:
            return
        self._written = 0
        data = bytes(self._flash_image()[:APP_SECTION_BYTES])
        end = len(data.rstrip(b"\xff"))
        image = Image(((0, data[:max(end, 2)]),), "usb upload")
        self.twin.write_flash(image)
        self._flash = None            # the next read comes from the rig

    # --- AVR109, as Caterina answers it
    NEEDS = {ord("A"): 2, ord("B"): 3, ord("g"): 3, ord("T"): 1, ord("l"): 1, ord("D"): 1, ord("c"): 1,
             ord("C"): 1, ord("x"): 1, ord("y"): 1, ord("H"): 3}

    def _feed(self, byte):
        self._pending.append(byte)
        cmd = self._pending[0]
        if cmd == ord("B") and len(self._pending) >= 4:
            need = 3 + (self._pending[1] << 8 | self._pending[2])
        else:
            need = self.NEEDS.get(cmd, 0)
        if len(self._pending) < 1 + need:
            return
        command, self._pending = bytes(self._pending), bytearray()
        self._last_command = time.monotonic()
        try:
            self._command(command)
        except Exception as exc:          # NOTE: e.g. the rig refusing what was written; the port lives on
            log.error("usb: %r failed: %s", chr(command[0]), exc)
            self._write(b"?")

    def _command(self, c):
        op = chr(c[0])
        if op in "PLTxyl":
            self._write(b"\r")
        elif op == "E":
            self._write(b"\r")
            self._leave("exit")
        elif op == "S":
            self._write(SOFTWARE_ID)
        elif op == "V":
            self._write(b"10")
        elif op == "v":
            self._write(b"?")
        elif op == "p":
            self._write(b"S")
        elif op == "a":
            self._write(b"Y")
        elif op == "b":
            self._write(b"Y" + bytes((PAGE >> 8, PAGE & 0xFF)))
        elif op == "t":
            self._write(b"\x44\x00")
        elif op == "s":
            self._write(SIGNATURE[::-1])
        elif op in "rFNQ":
            self._write(bytes((0x2F if op == "r" else {"F": 0xFF, "N": 0xD8, "Q": 0xCB}.get(op, 0xFF),)))
        elif op == "e":
            self._flash_image()[:APP_SECTION_BYTES] = b"\xff" * APP_SECTION_BYTES
            self._written += 1
            self._write(b"\r")
        elif op == "A":
            self._address = (c[1] << 8 | c[2]) << 1
            self._write(b"\r")
        elif op == "H":
            self._address = (c[1] << 16 | c[2] << 8 | c[3]) << 1
            self._write(b"\r")
        elif op == "B":
            self._block_write(c[3], c[4:])
        elif op == "g":
            self._block_read(c[1] << 8 | c[2], c[3])
        elif op == "R":
            flash = self._readable()
            self._write(flash[self._address + 1:self._address + 2] + flash[self._address:self._address + 1])
        elif op == "d":
            self._write(b"\xff")
        elif op == "\x1b":
            pass
        else:
            self._write(b"?")

    def _block_write(self, memory, data):
        if memory == ord("E"):
            log.info("usb: EEPROM writes are not passed to the rig; %d B ignored", len(data))
            self._address += len(data)
            self._write(b"\r")
            return
        if memory != ord("F"):
            self._write(b"?")
            return
        flash = self._flash_image()
        start = self._address
        if start + len(data) > APP_SECTION_BYTES:
            log.warning("usb: write at 0x%04x..0x%04x reaches the protected bootloader section; ignored",
                        start, start + len(data) - 1)
        else:
            page = start - start % PAGE
            flash[page:page + PAGE] = b"\xff" * PAGE          # Caterina erases the page, then fills it
            flash[start:start + len(data)] = data
            self._written += 1
            self._pages += 1
        self._address += len(data)
        self._write(b"\r")

    def _readable(self):
        self._commit()
        return self._flash_image()

    def _block_read(self, size, memory):
        if memory == ord("F"):
            flash = self._readable()
            data = bytes(flash[self._address:self._address + size]).ljust(size, b"\xff")
        elif memory == ord("E"):
            data = b"\xff" * size
        else:
            self._write(b"?")
            return
        self._address += size
        self._write(data)
