"""The twin's login shell on a real pty: the firmware's start-up sequence, Ctrl-C, run-bridge, quit, kill, restart."""

import os
import time

import pytest

from isas_crawler.twin.bridge import BridgeDaemon
from isas_crawler.twin.framing import FrameReader, encode
from isas_crawler.twin.shell import ASKFIRST, PROMPT, LoginShell


class Console:
    def __init__(self):
        self.master, self.slave = os.openpty()
        self.reader = FrameReader(self.master)
        self.shell = LoginShell(self.slave, daemon_factory=lambda fd: BridgeDaemon(fd, byte_gap=0.05))
        self.shell.start()

    def type(self, text):
        os.write(self.master, text)

    def expect(self, marker, timeout=2.0):
        return self.reader.read_until(marker, timeout)

    def start_bridge(self):
        """What the firmware's start-up does: Ctrl-C, two newlines, run-bridge, then XX100 until it answers."""
        self.type(b"\x03")
        self.type(b"\n")
        self.type(b"\n")
        self.type(b"run-bridge\n")
        self.expect(b"run-bridge\r\n")
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            self.type(encode(0, b"XX100"))
            frame = self.reader.read_frame(0.3)
            if frame is not None:
                return frame
        raise AssertionError("no reply to XX100")

    def close(self):
        self.shell.stop()
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def console():
    made = Console()
    yield made
    made.close()


def test_askfirst_echo_ctrl_c_and_unknown_commands(console):
    console.expect(ASKFIRST)
    console.type(b"\n")
    console.expect(PROMPT)
    console.type(b"ls -l")
    assert console.expect(b"ls -l") == b"ls -l"
    console.type(b"\x03")
    console.expect(b"^C\r\n" + PROMPT)
    console.type(b"\xf9frob\r\n")
    console.expect(b"-ash: \xf9frob: not found\r\n" + PROMPT)
    console.type(b"abc\x7f\x7fx\n")
    console.expect(b"-ash: ax: not found")


def test_firmware_start_up_reaches_the_bridge_and_quit_returns_to_the_prompt(console):
    assert console.start_bridge() == (0, b"\x00161")
    assert console.shell.bridge_running
    console.type(encode(1, b"k"))
    assert console.reader.read_frame(1) == (1, b"")
    console.type(encode(2, b"X" * 5))
    assert console.reader.read_frame(1) == (2, b"")
    console.expect(PROMPT)
    assert console.shell.bridge_exits == ["quit"]
    console.type(b"echo hi\n")
    console.expect(b"hi\r\n" + PROMPT)


def test_kill_bridge_brings_back_askfirst(console):
    console.start_bridge()
    console.shell.kill_bridge()
    console.expect(ASKFIRST)
    assert console.shell.bridge_exits == ["killed"]
    assert console.start_bridge() == (0, b"\x00161")   # the firmware's own start-up brings it back


def test_restarted_daemon_ignores_the_old_index_until_resync(console):
    console.start_bridge()
    console.type(encode(1, b"k"))
    assert console.reader.read_frame(1) == (1, b"")
    console.shell.restart_bridge()
    deadline = time.monotonic() + 2
    while console.shell.bridge_exits != ["restarted"]:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.1)
    console.type(encode(2, b"k"))
    assert console.reader.read_frame(0.4) is None       # fresh daemon: expected index 999, nothing cached
    console.type(encode(3, b"XX100"))
    assert console.reader.read_frame(1) == (3, b"\x00161")
    console.type(encode(4, b"k"))
    assert console.reader.read_frame(1) == (4, b"")
