#!/usr/bin/env python3
"""Smoke test of the real firmware ELF in the rig, with a minimal Linux half of the Bridge on the pty.

Checks: the Bridge start-up bytes (quit packet, Ctrl-C, newlines, run-bridge, XX100), 50 Hz servo frames with
the widths the firmware commands, `US` readings against the rig's ranges, `IMU` against the rig's registers, the
stack high-water mark. The Bridge half here knows only what one REST request needs (N k K L l j); the full
emulation is the twin's (host_sdk). Usage: firmware_smoke.py [--rig PATH] FIRMWARE.elf
"""
import argparse
import importlib.util
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rigclient import Rig, RigError  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", ".."))
QUIT = bytes.fromhex("FF0000055858585858" "7FF9")
SOUND_MPS = 343.0


def _load_framing():
    """The twin's Bridge framing (host_sdk), loaded by path: one implementation, and no SDK package import here."""
    path = os.path.join(ROOT, "host_sdk", "src", "isas_crawler", "twin", "framing.py")
    spec = importlib.util.spec_from_file_location("bridge_framing", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_framing = _load_framing()
crc16 = _framing.crc16_mcrf4xx
frame = _framing.encode


class MiniBridge:
    """One REST request at a time through the firmware's BridgeServer-style socket calls."""

    def __init__(self, rig):
        self.rig = rig
        self.last_index = None
        self.last_reply = b""
        self.request = None      # bytes waiting to be accepted and read
        self.accepted = False
        self.response = b""
        self.closed = False
        self.packets = []

    def packet(self, timeout):
        """Next valid packet (index, payload) from the pty; raw text in between is skipped."""
        r = self.rig
        end = time.monotonic() + timeout
        while True:
            r.read_pty(b"\xff", max(0.01, end - time.monotonic()))
            head = r.read_pty(3, 1.0)
            n = head[1] << 8 | head[2]
            body = r.read_pty(n + 2, 1.0)
            payload, crc = body[:n], body[n] << 8 | body[n + 1]
            if crc16(b"\xff" + head + payload) == crc:
                return head[0], payload

    def serve(self, until, timeout):
        end = time.monotonic() + timeout
        while not until():
            if time.monotonic() > end:
                raise RigError("bridge: gave up waiting")
            idx, p = self.packet(end - time.monotonic())
            self.packets.append(p)
            if p == QUIT[4:9]:
                continue                        # no old bridge running: the quit packet goes unanswered
            if len(p) == 5 and p[:2] == b"XX":
                self.last_index = None          # resync, as packet.py does
            if idx == self.last_index:
                self.rig.write_pty(frame(idx, self.last_reply))
                continue
            reply = self.execute(p)
            self.last_index, self.last_reply = idx, reply
            self.rig.write_pty(frame(idx, reply))

    def execute(self, p):
        c = p[:1]
        if p == b"XX100":
            return b"\x00161"
        if c == b"N":
            return b"\x01"
        if c == b"k":
            if self.request is not None and not self.accepted:
                self.accepted = True
                return b"\x07"
            return b""
        if c == b"K":
            if self.accepted and self.request:
                out, self.request = self.request[:p[2]], self.request[p[2]:]
                return out
            return b""
        if c == b"L":
            return b"\x01"
        if c == b"l":
            self.response += p[2:]
            return b""
        if c == b"j":
            self.closed = True
            return b""
        return b""

    def rest(self, path, timeout=20.0):
        """Deliver `path` + CR LF as one client; return (status, body)."""
        self.request, self.accepted, self.response, self.closed = path.encode() + b"\r\n", False, b"", False
        self.serve(lambda: self.closed, timeout)
        head, _, body = self.response.partition(b"\r\n\r\n")
        status = int(head.split(b"\r\n")[0].split()[1])
        return status, json.loads(body)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default=os.path.join(ROOT, "build", "hil", "crawler-rig"))
    ap.add_argument("--speed", default="0")
    ap.add_argument("elf")
    a = ap.parse_args()
    if not os.path.exists(a.elf):
        sys.exit("firmware_smoke: no firmware ELF at %s (build it: pio run -e yun_debian)" % a.elf)
    t_wall = time.monotonic()
    with Rig(a.rig, a.elf, "--speed", a.speed, timeout=120) as r:
        r.cmd("ranges 412 none 1500 87")
        r.cmd("imu 100 -200 16384 131 -262 0 -1000")
        start = r.read_pty(len(QUIT), 10)
        assert start == QUIT, start
        text = r.read_pty(b"run-bridge\n", 10)
        assert text == b"\x03\n\nrun-bridge\n", text
        print("boot: quit packet %s, then %r" % (QUIT.hex(" "), text))
        b = MiniBridge(r)
        b.serve(lambda: any(p[:1] == b"N" for p in b.packets), 20)
        print("bridge up: XX100 answered, listening on port %d" % int.from_bytes(b.packets[-1][1:3], "big"))
        for path, want in [("US/0/3", 412), ("US/2/1", 1500), ("US/3/2", 87), ("US/1/1", None)]:
            st, js = b.rest(path)
            assert st == 200, (path, st, js)
            for mm in js["mm"]:
                if want is None:
                    assert mm is None, js
                else:
                    assert abs(mm - want) <= 2, (path, js)
            print("%-7s -> %s %s" % (path, st, json.dumps(js)))
        r.cmd("fault inh_float on")
        st, js = b.rest("US/0/2")
        r.cmd("fault inh_float off")
        assert st != 200 or js["mm"] == [None, None], js
        print("US/0/2 with inh_float -> %s %s" % (st, json.dumps(js)))
        st, js = b.rest("IMU")
        print("IMU     -> %s %s" % (st, json.dumps(js)))
        assert st == 200 and js["ax_mg"] == round(100 * 1000 / 16384) and js["az_mg"] == 1000, js
        print("rig imu:", r.cmd("imu"))
        for fault in ("imu_absent", "imu_stuck"):
            r.cmd("fault %s on" % fault)
            st, js = b.rest("IMU")
            assert st != 200 and "err" in js, (fault, st, js)
            r.cmd("fault %s off" % fault)
            print("IMU with %-10s -> %s %s" % (fault, st, json.dumps(js)))
        st, js = b.rest("IMU")
        assert st == 200 and js["az_mg"] == 1000, js
        st, js = b.rest("STATUS")
        print("STATUS  -> %s %s" % (st, json.dumps(js)))
        trace = r.cmd("servo trace").split()[6:]
        per = [int(p.split(",")[3]) for p in trace if p.split(",")[3] != "0"]
        widths = sorted({(p.split(",")[0], p.split(",")[2]) for p in trace})
        assert per and all(19990 <= x <= 20010 for x in per), per[:20]
        print("servo: %d pulses, periods %d..%d us, (servo, width) seen: %s" % (len(trace), min(per), max(per), widths))
        st, js = b.rest("SERVO/2/1600")
        assert st == 200 and js == {"servo": 2, "us": 1600}, js
        since = r.fields(r.cmd("time"))["t_us"]
        time.sleep(0.3)
        ch2 = [int(p.split(",")[2]) for p in r.cmd("servo trace since " + since).split()[6:] if p[0] == "2"]
        assert ch2 and abs(ch2[-1] - 1600) <= 1, ch2
        print("SERVO/2/1600 -> %s; servo 2 ramps %d..%d us, settles at %d" % (json.dumps(js), ch2[0], max(ch2), ch2[-1]))
        since = r.fields(r.cmd("time"))["t_us"]
        st, js = b.rest("MOVE/40/-30/30/20/80/1", timeout=60)
        assert st == 200 and js["done"] == 1, js
        moved = r.cmd("servo trace since " + since).split()[6:]
        last, steps, edge = {}, 0, []
        for p in moved:
            ch, t, w, per, fl = p.split(",")
            if fl != "p":
                # NOTE: the firmware's ISR ends a pulse up to ~1 us late; at a limit that shows as MAX+1
                assert fl in ("pH", "pL") and (1999 <= int(w) <= 2001 or 999 <= int(w) <= 1001), p
                edge.append(p)
            if ch in last:
                steps = max(steps, abs(int(w) - last[ch]))
            last[ch] = int(w)
        assert steps <= 21, steps
        print("MOVE    -> %s %s; %d pulses, largest step per frame %d us, %d flagged 1 us past a limit: %s"
              % (st, json.dumps(js), len(moved), steps, len(edge), edge[:4]))
        print("stack:", r.cmd("stack"))
        print("speed:", r.cmd("speed"))
        print("events:", r.events)
        assert not [e for e in r.events if "crash" in e or "watchdog" in e], r.events
    # CONSOLE mode from EEPROM (config.h EEPROM_CONSOLE_ADDR, magic 0xA0 | mode): a line console on Serial1
    with Rig(a.rig, a.elf, "--speed", a.speed, "--eeprom-byte", "0=0xA1", timeout=60) as r:
        r.cmd("range 0 250")
        r.write_pty(b"US,0,2\n")
        line = r.read_pty(b"}\n", 20).decode().strip()
        js = json.loads(line)
        assert js["us"] == 0 and all(abs(mm - 250) <= 2 for mm in js["mm"]), js
        r.write_pty(b"CONSOLE\n")
        print("Serial1 console (EEPROM 0=0xA1): US,0,2 -> %s; CONSOLE -> %s" % (line, r.pty_line(10)))
    print("firmware smoke: ok (%.1f s wall)" % (time.monotonic() - t_wall))


if __name__ == "__main__":
    main()
