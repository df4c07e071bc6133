"""Firmware images as Intel HEX: read and checked (before anything is copied to a robot), and written.

Standard library only: the twin's USB bootloader and the Wi-Fi flashing path use the same checks. An image is
refused when it is not Intel HEX (a bad record, checksum, record type or no end-of-file record) or when any of its
bytes lies outside the ATmega32U4's application section (limits.APP_SECTION_BYTES, 28,672 B below the Caterina bootloader at 0x7000).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .. import limits

APP_SECTION_BYTES = limits.APP_SECTION_BYTES   # config.h (the bootloader owns 0x7000..0x7FFF)
FLASH_BYTES = limits.FLASH_BYTES               # ATmega32U4
SIGNATURE = bytes((0x1E, 0x95, 0x87))   # ATmega32U4
MAX_FILE_BYTES = 1 << 20        # NOTE: bounded read; a 28 KB image is about 80 KB of text


class ImageError(ValueError):
    """The file is not a flashable image (its text says why: where, and what is wrong)."""


@dataclass(frozen=True)
class Image:
    """A flash image: bytes by address (contiguous runs), as an Intel HEX file described them."""
    runs: tuple          # ((address, bytes), ...) sorted, non-overlapping
    source: str = "<image>"

    @property
    def end(self):
        """One past the highest address written (what must fit into the application section)."""
        return max((a + len(d) for a, d in self.runs), default=0)

    @property
    def size(self):
        """Bytes the image holds (avrdude's "N bytes of flash written")."""
        return sum(len(d) for _, d in self.runs)

    def flat(self, length=None, fill=0xFF):
        """The image as one bytes object from address 0, erased flash (0xFF) in the gaps."""
        out = bytearray([fill]) * (self.end if length is None else length)
        for address, data in self.runs:
            out[address:address + len(data)] = data
        return bytes(out)

    def to_hex(self):
        return to_hex(self.runs)


def parse_hex(text: str, source="<image>", limit=APP_SECTION_BYTES) -> Image:
    """Image of Intel HEX text; ImageError on anything avrdude would not write into `limit` bytes of flash."""
    memory = {}
    base = 0
    ended = False
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        where = f"{source}:{number}"
        if ended:
            raise ImageError(f"{where}: data after the end-of-file record")
        if not line.startswith(":"):
            raise ImageError(f"{where}: not Intel HEX (a record starts with ':')")
        try:
            record = bytes.fromhex(line[1:])
        except ValueError:
            raise ImageError(f"{where}: not Intel HEX (non-hex characters)") from None
        if len(record) < 5 or len(record) != 5 + record[0]:
            raise ImageError(f"{where}: record length does not match its byte count")
        if sum(record) & 0xFF:
            raise ImageError(f"{where}: checksum mismatch")
        count, offset, kind, data = record[0], record[1] << 8 | record[2], record[3], record[4:-1]
        if kind == 0x00:
            address = base + offset
            if address + count > limit:
                raise ImageError(f"{where}: data at 0x{address:04x}..0x{address + count - 1:04x} lies beyond the "
                                 f"{limit} B application section (image too large)")
            for i, byte in enumerate(data):
                if address + i in memory and memory[address + i] != byte:
                    raise ImageError(f"{where}: address 0x{address + i:04x} written twice with different values")
                memory[address + i] = byte
        elif kind == 0x01:
            ended = True
        elif kind == 0x02 and count == 2:
            base = (data[0] << 8 | data[1]) << 4
        elif kind == 0x04 and count == 2:
            base = (data[0] << 8 | data[1]) << 16
        elif kind in (0x03, 0x05) and count == 4:
            pass                              # start address: meaningless on an AVR, as avrdude ignores it
        else:
            raise ImageError(f"{where}: record type 0x{kind:02x} with {count} bytes is not Intel HEX")
    if not ended:
        raise ImageError(f"{source}: no end-of-file record (truncated, or not Intel HEX)")
    if not memory:
        raise ImageError(f"{source}: no data records (an empty image)")
    runs = []
    for address in sorted(memory):
        if runs and runs[-1][0] + len(runs[-1][1]) == address:
            runs[-1][1].append(memory[address])
        else:
            runs.append((address, bytearray([memory[address]])))
    return Image(tuple((a, bytes(d)) for a, d in runs), source)


def load_hex(path, limit=APP_SECTION_BYTES, name=None) -> Image:
    """Image of an Intel HEX file; ImageError for a missing, huge, binary or invalid file (named `name` in it)."""
    path = Path(path)
    shown = name or str(path)
    try:
        with open(path, "rb") as stream:
            raw = stream.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ImageError(f"{shown}: {exc.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ImageError(f"{shown}: over {MAX_FILE_BYTES} B, not a firmware image for a 32 KB flash")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise ImageError(f"{shown}: not Intel HEX (binary data; give the .hex, not the .elf or .bin)") from None
    return parse_hex(text, shown, limit)


def to_hex(runs, record_bytes=16) -> str:
    """Intel HEX text for ((address, bytes), ...) below 1 MB: data records, extended segment records, EOF."""
    lines = []
    segment = 0
    for address, data in runs:
        for start in range(0, len(data), record_bytes):
            at = address + start
            chunk = data[start:start + record_bytes]
            if at >> 16 != segment:
                segment = at >> 16
                lines.append(_record(0, 0x02, bytes(((segment << 12) >> 8 & 0xFF, 0))))
            lines.append(_record(at & 0xFFFF, 0x00, chunk))
    lines.append(":00000001FF")
    return "\n".join(lines) + "\n"


def _record(offset, kind, data):
    body = bytes((len(data), offset >> 8 & 0xFF, offset & 0xFF, kind)) + bytes(data)
    return ":" + (body + bytes(((-sum(body)) & 0xFF,))).hex().upper()
