"""Differential test: the native tests' fake Linux side of the Bridge must answer as twin/bridge.py does.

twin/bridge.py is the one Linux side (the twin and the HIL suite run the real ELF against it). The firmware's
native tests need a double of it in simulated time that can drop, corrupt or duplicate replies on demand:
tests/firmware/test_bridge/fake_bridge.cpp, built here as build/fuzz/bridge_shim.so (tests/fuzz/Makefile,
`shim`) and called through ctypes. Both get the same byte streams: random sequences of packets of the commands the
firmware sends (X reset/quit, k accept, K read, l write, L connected, j close; N is left out, as bridge.py binds
a real socket for it) with in-order, repeated and stray indexes, empty and malformed payloads, and packets with a
broken CRC. The bytes each sends back (frames, and bridge.py's "Goodbye..." before the quit reply) must be equal.
What this holds the two to: packet.py's rules (the first expected index 999, the resync on a 5-byte XX payload,
the cached reply re-sent for a repeated index and stamped with it, packets with a bad CRC dropped, the quit),
the reset's answers and the replies to unknown or missing socket ids; with no listener and no client, the
socket commands' data paths are left to the native tests of the firmware and to the HIL suite.
ISAS_DIFF_SEED and ISAS_DIFF_LINES (sequences / 10) change the seed and the amount.
"""
from __future__ import annotations

import ctypes
import fcntl
import os
import random
import select
import subprocess
from pathlib import Path

import pytest

from isas_crawler.twin.bridge import BridgeDaemon
from isas_crawler.twin.framing import encode

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SHIM = ROOT / "build" / "fuzz" / "bridge_shim.so"
SEED = int(os.environ.get("ISAS_DIFF_SEED", "20261216"))
SEQUENCES = max(50, int(os.environ.get("ISAS_DIFF_LINES", "10000")) // 10)


@pytest.fixture(scope="module")
def fake():
    subprocess.run(["make", "-s", "-C", str(HERE), "shim"], check=True)
    lib = ctypes.CDLL(str(SHIM))
    lib.fb_feed.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_size_t]
    lib.fb_feed.restype = ctypes.c_int
    lib.fb_running.restype = ctypes.c_int
    return lib


class Linux:
    """twin/bridge.py's daemon on two pipes: what the sketch sends goes in, what the daemon writes comes out."""

    def __init__(self):
        self.to_daemon_r, self.to_daemon_w = os.pipe()
        self.from_daemon_r, self.from_daemon_w = os.pipe()
        fcntl.fcntl(self.from_daemon_r, fcntl.F_SETFL, os.O_NONBLOCK)
        self.daemon = BridgeDaemon(self.to_daemon_r, self.from_daemon_w, byte_gap=0.001)
        self.running = True

    def feed(self, data: bytes) -> bytes:
        os.write(self.to_daemon_w, data)
        while self.running and select.select([self.to_daemon_r], [], [], 0)[0]:  # until the daemon ran dry
            frame = self.daemon._read_frame()
            if frame is not None and self.daemon._handle(*frame) == "quit":
                self.running = False
        out = b""
        while True:
            try:
                chunk = os.read(self.from_daemon_r, 65536)
            except BlockingIOError:
                return out
            out += chunk

    def close(self):
        for fd in (self.to_daemon_r, self.to_daemon_w, self.from_daemon_r, self.from_daemon_w):
            os.close(fd)


def payload(rng: random.Random) -> bytes:
    kind = rng.randrange(12)
    cid = rng.randrange(4)
    if kind == 0:
        return b"XX100"
    if kind == 1:  # a quit ("XXXXX") or a short packet that starts like one (bridge.py's 5-byte quit test)
        return b"XXXXX" if rng.random() < 0.3 else b"X" + rng.randbytes(rng.randrange(6))
    if kind == 2:
        return b"XX" + bytes(rng.choice(b"0123456789X") for _ in range(3))
    if kind == 3:
        return b"k"
    if kind == 4:
        return b"K" + bytes((cid, rng.randrange(1, 65)))[:rng.randrange(3)]
    if kind == 5:
        return b"l" + bytes((cid,)) + rng.randbytes(rng.randrange(8))
    if kind == 6:
        return b"L" + bytes((cid,))[:rng.randrange(2)]
    if kind == 7:
        return b"j" + bytes((cid,))[:rng.randrange(2)]
    if kind == 8:
        return b""
    return rng.choice([b"XX100", b"k", b"L\x00", b"j\x01"])


def stream(rng: random.Random, index: int) -> tuple[bytes, int]:
    """One packet's bytes (sometimes with a broken CRC, sometimes a repeat or a stray index) and the next index."""
    p = payload(rng)
    roll = rng.random()
    use = index if roll < 0.7 else (index - 1) & 0xFF if roll < 0.85 else rng.randrange(256)
    frame = bytearray(encode(use, p))
    if rng.random() < 0.05:
        frame[-1] ^= 0x01
    return bytes(frame), (use + 1) & 0xFF


def test_the_fake_bridge_answers_as_bridge_py(fake):
    rng = random.Random(SEED)
    out = ctypes.create_string_buffer(4096)
    differ = []
    packets = 0
    for seq in range(SEQUENCES):
        fake.fb_reset()
        linux = Linux()
        try:
            index = rng.randrange(256)
            history = []
            for _ in range(rng.randrange(1, 25)):
                data, index = stream(rng, index)
                history.append(data.hex(" "))
                n = fake.fb_feed(data, len(data), out, len(out))
                assert n >= 0, "shim buffer too small"
                got_fake, got_linux = out.raw[:n], linux.feed(data)
                packets += 1
                if got_fake != got_linux:
                    differ.append(f"  sequence {seq}, after {' | '.join(history[-4:])}:\n"
                                  f"    fake {got_fake.hex(' ') or '(nothing)'}\n"
                                  f"    bridge.py {got_linux.hex(' ') or '(nothing)'}")
                    break
                if not linux.running:
                    assert not fake.fb_running(), "bridge.py quit, the fake did not"
                    break
        finally:
            linux.close()
    assert not differ, f"{len(differ)} of {SEQUENCES} sequences differ (seed {SEED}):\n" + "\n".join(differ[:10])
    assert packets > SEQUENCES
