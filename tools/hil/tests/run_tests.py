#!/usr/bin/env python3
"""The rig's own tests: build/hil/crawler-rig against the AVR test programs in tests/avr/.

Run by `make -C tools/hil check` (or directly: run_tests.py --rig PATH --programs DIR [unittest args]).
Each test starts the rig free-running (--speed 0) with a wall-clock limit, so nothing can hang. The rig is driven
through the project's one rig client, isas_crawler.twin.rig (standard library only; loaded from host_sdk/src).
"""
import argparse
import logging
import os
import socket
import subprocess
import sys
import tempfile
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "host_sdk", "src"))
from isas_crawler import limits  # noqa: E402  (generated from config.h)
from isas_crawler.twin.rig import Pty, Rig  # noqa: E402
RIG = os.path.join(ROOT, "build", "hil", "crawler-rig")
PROGRAMS = os.path.join(ROOT, "build", "hil", "tests")


SOUND_MPS = limits.SONAR_SPEED_OF_SOUND_MM_S / 1000.0


def program(name):
    return os.path.join(PROGRAMS, name + ".elf")


class ProgramRig(Rig):
    """The rig running one AVR test program, its pty open as `port`; `ask` sends a one-letter command."""

    def __init__(self, name, *args, speed=0, timeout=30, seed=1):
        super().__init__(program(name), RIG, speed=speed, seed=seed, extra_args=("--timeout", str(timeout), *args))
        self.port = None

    def start(self, timeout=10.0):
        super().start(timeout)
        self.port = Pty(self.pty)
        return self

    def stop(self, timeout=3.0):
        if self.port is not None:
            self.port.close()
            self.port = None
        return super().stop(timeout)

    def ask(self, c, timeout=10.0):
        """One-letter command to the test program, its one-line answer."""
        self.port.write(c.encode())
        return self.port.line(timeout)


def start(name, *args, **kwargs):
    return ProgramRig(name, *args, **kwargs).start()


def fields(text):
    """`echo us=1 icp=1` (a test program's answer or a rig reply) -> {'us': '1', 'icp': '1'}."""
    return dict(t.split("=", 1) for t in text.split() if "=" in t)


def echo_us(answer):
    """'echo us=2401 …' -> 2401; 'none' -> None."""
    if answer == "none":
        return None
    assert answer.startswith("echo us="), answer
    return int(fields(answer)["us"])


def round_trip_us(mm):
    return 2.0 * mm / SOUND_MPS * 1000.0


class Control(unittest.TestCase):
    def test_replies_and_errors(self):
        with start("probe") as r:
            self.assertEqual(r.command("ping").line, "ok pong")
            t1 = int(r.command("time").values["t_us"])
            t2 = int(r.command("time").values["t_us"])
            self.assertGreaterEqual(t2, t1)
            for bad, reason in [("bogus", "syntax"), ("range 4 100", "range"), ("range 0 -1", "range"),
                                ("range 0 12x", "range"), ("range 0", "syntax"), ("noise 0 -2", "range"),
                                ("imu 1 2 3", "syntax"), ("imu 1 2 3 4 5 6 40000", "range"),
                                ("fault nosuch on", "range"), ("fault imu_stuck maybe", "range"),
                                ("gyro 1 0", "range"), ("gyro 40000 10", "range"), ("gyro x", "syntax"),
                                ("gyro 1 2 3", "syntax"), ("gyro_errors 1", "syntax"),
                                ("gyro_errors 0 -1", "range"), ("gyro_errors 0 1 -3", "range"),
                                ("speed -1", "range"), ("eeprom 1024", "range"), ("eeprom_write 0 abc", "range"),
                                ("servo trace since x", "range"), ("seed -5", "range"), ("lease -1", "range"),
                                ("lease 20000000", "range"), ("lease 1 2", "syntax"), ("", "syntax")]:
                rep = r.request(bad)
                self.assertTrue(rep.startswith("err " + reason), (bad, rep))
            self.assertTrue(r.request("x" * 300).startswith("err syntax line longer"))
            self.assertEqual(r.command("ping").line, "ok pong")       # nothing lost after bad input
            self.assertEqual(r.command("ranges 1 2 3 none").line, "ok ranges 1,2,3,none")
            r.command("noise 2 1.5").line
            self.assertEqual(r.command("ranges").line, "ok ranges 1,2,3,none noise=0,0,1.5,0")
            self.assertEqual(r.command("fault").line, "ok fault inh_float=off servo_unpowered=off imu_absent=off imu_stuck=off")
            self.assertEqual(r.command("quit").line, "ok bye")
            self.assertEqual(r.wait(5), 0)

    def test_stdin_eof_ends_the_rig(self):
        with start("probe") as r:
            self.assertEqual(r.hang_up(), 0)

    def test_wall_timeout(self):
        with start("probe", speed=1, timeout=0.5) as r:
            self.assertEqual(r.wait(5), 3)

    def test_sim_limit(self):
        r = start("probe", "--sim-limit", "0.2")
        t = int(r.wait_event("limit")["t_us"])
        self.assertTrue(200000 <= t <= 202000, t)
        self.assertEqual(r.wait(5), 0)
        r.stop()

    def test_bad_arguments(self):
        big = tempfile.NamedTemporaryFile(suffix=".bin", delete=False)
        big.write(bytes(1025))
        big.close()
        self.addCleanup(os.unlink, big.name)
        for args in (["/nonexistent.elf"], ["--speed", "fast", program("probe")],
                     ["--eeprom-byte", "2000=1", program("probe")], ["--eeprom-hex", "abc", program("probe")],
                     ["--nosuch", program("probe")], [os.path.join(HERE, "run_tests.py")],
                     ["--eeprom", big.name, program("probe")], ["--eeprom", "/nonexistent.bin", program("probe")],
                     ["--trace", "0", program("probe")], ["--speed"], [program("probe"), program("probe")]):
            p = subprocess.run([RIG, *args], stdin=subprocess.DEVNULL, capture_output=True, timeout=10)
            self.assertEqual(p.returncode, 1, args)
            self.assertIn(b"crawler-rig", p.stderr, args)

    def test_unix_socket(self):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "rig.sock")
            p = subprocess.Popen([RIG, "--speed", "0", "--timeout", "20", "--control", path, program("probe")],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            try:
                for _ in range(100):
                    if os.path.exists(path):
                        break
                    time.sleep(0.05)
                for _ in range(2):       # a client may leave and the next one is served
                    s = socket.socket(socket.AF_UNIX)
                    s.settimeout(5)
                    s.connect(path)
                    f = s.makefile("rw")
                    self.assertTrue(f.readline().startswith("event pty /dev/pts/"))
                    self.assertTrue(f.readline().startswith("event ready "))
                    f.write("ping\n")
                    f.flush()
                    self.assertEqual(f.readline().strip(), "ok pong")
                    f.close()
                    s.close()
                s = socket.socket(socket.AF_UNIX)
                s.settimeout(5)
                s.connect(path)
                f = s.makefile("rw")
                f.readline(), f.readline()
                f.write("quit\n")
                f.flush()
                self.assertEqual(f.readline().strip(), "ok bye")
                f.close()
                s.close()
                self.assertEqual(p.wait(5), 0)
                self.assertFalse(os.path.exists(path))
            finally:
                if p.poll() is None:
                    p.kill()
                p.wait(5)
                p.stderr.close()


class Uart(unittest.TestCase):
    def test_both_directions_and_xoff(self):
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.ask("d"), "echo later")
            data = bytes(range(32, 127)) * 4          # 380 bytes: far more than the 64-entry RX FIFO
            r.port.write(data)
            self.assertEqual(r.port.read(len(data)), data)
            u = r.command("uart").values
            self.assertEqual(int(u["baud"]), limits.BRIDGE_BAUD)
            self.assertEqual(u["dropped"], "0")
            self.assertGreater(int(u["xoffs"]), 0)           # the FIFO did fill, and nothing was lost
            self.assertGreaterEqual(int(u["rx"]), len(data) + 1)

    def test_pty_link(self):
        with tempfile.TemporaryDirectory() as d:
            link = os.path.join(d, "ttyATH0")
            with start("probe", "--pty-link", link) as r:
                self.assertEqual(os.path.realpath(link), os.path.realpath(r.pty))
            self.assertFalse(os.path.lexists(link))


class Eeprom(unittest.TestCase):
    def test_preloads(self):
        with tempfile.NamedTemporaryFile(suffix=".bin", delete=False) as f:
            f.write(bytes([0x11, 0x22]))
        try:
            with start("probe", "--eeprom", f.name, "--eeprom-hex", "33", "--eeprom-byte", "3=0x44") as r:
                r.port.line()
                self.assertEqual(r.ask("e"), "eeprom 3322ff44")
                self.assertEqual(r.command("eeprom 0 4").line, "ok eeprom addr=0x000 3322ff44")
                r.command("eeprom_write 2 a5").line
                self.assertEqual(r.ask("e"), "eeprom 3322a544")
        finally:
            os.unlink(f.name)


class Sonar(unittest.TestCase):
    def test_ranges_no_target_and_icp(self):
        with start("probe") as r:
            r.port.line()
            r.command("ranges 412 none 1200 37").line
            for s, mm in [(0, 412), (2, 1200), (3, 37)]:
                a = r.ask(str(s))
                self.assertAlmostEqual(echo_us(a), round_trip_us(mm), delta=3, msg=a)
                f = fields(a)
                self.assertEqual(f["icp"], "1")                        # Timer1 input capture saw both edges
                self.assertAlmostEqual(int(f["icr_fall"]) / 2, round_trip_us(mm), delta=2)
                self.assertAlmostEqual(int(f["rise_ticks"]) / 2, 400, delta=3)   # default start delay
            self.assertAlmostEqual(echo_us(r.ask("1")), 38000, delta=3)       # nothing in range
            self.assertEqual(r.command("sonar").line.split()[1], "pings=1,1,1,1")

    def test_short_and_busy_triggers(self):
        with start("probe") as r:
            r.port.line()
            r.command("range 0 500").line
            self.assertEqual(r.ask("t"), "none")                 # 5 us trigger: no ping
            self.assertAlmostEqual(echo_us(r.ask("b")), round_trip_us(500), delta=3)
            f = r.command("sonar").values
            self.assertEqual((f["short"], f["busy"], f["pings"]), ("1", "1", "1,0,0,0"))

    def test_inhibit_floating(self):
        with start("probe") as r:
            r.port.line()
            r.command("ranges 300 300 300 300").line
            r.command("fault inh_float on").line
            self.assertEqual(r.ask("0"), "none")
            self.assertIn("trig_mux=float echo_mux=float", r.command("mux").line)
            r.command("fault inh_float off").line
            self.assertIsNotNone(echo_us(r.ask("0")))
            self.assertIn("trig_mux=on echo_mux=on", r.command("mux").line)
            self.assertEqual(r.ask("f"), "none")                 # the firmware left INH as a bare input
            self.assertIn("trig_inh=float echo_inh=float", r.command("mux").line)

    def test_noise_is_seeded(self):
        def readings(seed):
            with start("probe", seed=seed) as r:
                r.port.line()
                r.command("range 0 1000").line
                r.command("noise 0 20").line
                return [echo_us(r.ask("0")) for _ in range(8)]
        a, b, c = readings(7), readings(7), readings(8)
        self.assertEqual(a, b)
        self.assertNotEqual(a, c)
        self.assertGreater(len(set(a)), 4)
        mean_mm = sum(a) / len(a) * SOUND_MPS / 2000.0
        self.assertAlmostEqual(mean_mm, 1000, delta=30)

    def test_echo_queue_one_per_ping_then_the_static_range(self):
        with start("probe") as r:
            r.port.line()
            self.assertEqual(float(r.command("sonar").values["sound_mps"]), SOUND_MPS)   # config.h's, by default
            r.command("range 0 800").line
            r.command("noise 0 50").line                                    # the static range's noise: not the queue's
            self.assertEqual(r.command("echoes 0 500 none 2000us 37.5").line, "ok echoes 0 queued=4")
            self.assertEqual(r.command("echoes 1 300").line, "ok echoes 1 queued=1")
            self.assertEqual(r.command("echoes").values["queued"], "4,1,0,0")
            got = [echo_us(r.ask("0")) for _ in range(4)]
            self.assertAlmostEqual(got[0], round_trip_us(500), delta=3)
            self.assertAlmostEqual(got[1], 38000, delta=3)          # none: a dropout, the idle pulse
            self.assertAlmostEqual(got[2], 2000, delta=3)
            self.assertAlmostEqual(got[3], round_trip_us(37.5), delta=3)
            rest = [echo_us(r.ask("0")) for _ in range(6)]           # empty: the static range, with its noise
            self.assertAlmostEqual(sum(rest) / 6, round_trip_us(800), delta=3 * 50 * 2000 / SOUND_MPS / 6 ** 0.5 + 3)
            self.assertGreater(len(set(rest)), 3)
            f = r.command("echoes").values
            self.assertEqual((f["queued"], f["used"], f["fallback"]), ("0,1,0,0", "4,0,0,0", "6,0,0,0"))
            r.command("sound 171.5").line                                    # the air's speed, at the ping: half as fast
            r.command("echoes 0 500").line
            self.assertAlmostEqual(echo_us(r.ask("0")), 2 * round_trip_us(500), delta=5)
            r.command("sound %g" % SOUND_MPS).line
            for bad in ("echoes 0 -1", "echoes 0 10001", "echoes 0 0us", "echoes 0 70000us", "echoes 0 12x",
                        "echoes 4 100", "echoes all 100", "echoes 0", "echoes 0 100 bogus"):
                self.assertTrue(r.request(bad).startswith("err "), bad)
            self.assertEqual(r.command("echoes").values["queued"], "0,1,0,0")   # a bad line queues nothing
            for _ in range(8):
                r.command("echoes 2 " + " ".join(["100"] * 32)).line
            self.assertTrue(r.request("echoes 2 100").startswith("err range echo queue of sensor 2 full (256 of 256"))
            self.assertEqual(r.command("echoes all clear").line, "ok echoes all clear")
            self.assertEqual(r.command("echoes").values["queued"], "0,0,0,0")

    def test_parameters(self):
        with start("probe") as r:
            r.port.line()
            r.command("range 0 686").line
            r.command("sound 686").line
            r.command("echo_delay 1000").line
            f = fields(r.ask("0"))
            self.assertAlmostEqual(int(f["us"]), 2000, delta=3)
            self.assertAlmostEqual(int(f["rise_ticks"]) / 2, 1000, delta=3)


class Imu(unittest.TestCase):
    def test_registers_and_faults(self):
        with start("probe") as r:
            r.port.line()
            r.command("imu 100 -200 16384 1 2 3 -500").line
            self.assertEqual(r.ask("i"), "imu who=68 pwr=40 asleep=" + "00" * 14 +
                             " data=0064ff384000fe0c000100020003")
            self.assertIn("asleep=0", r.command("imu").line)
            r.command("fault imu_absent on").line
            self.assertTrue(r.ask("i").startswith("imu nack"))
            r.command("fault imu_absent off").line
            r.command("fault imu_stuck on").line
            self.assertTrue(r.ask("i").startswith("imu timeout"))
            r.command("fault imu_stuck off").line
            self.assertTrue(r.ask("i").startswith("imu who=68 pwr=01 "))   # the bus recovers

    def test_gyro_segments_play_in_simulated_time(self):
        """`gyro GZ US` plays a z rate for US of simulated time from the moment it is pushed, on top of the value
        `imu` set; segments that overlap add up. Both bytes of GYRO_ZOUT come from one sample."""
        with start("probe") as r:
            r.port.line()
            r.command("imu 0 0 16384 0 0 3 0").line
            r.ask("i")                                     # wakes the part
            gz = lambda: r.ask("i").split("data=")[1][24:28]
            self.assertEqual(gz(), "0003")
            f = r.command("gyro 1000 300000").values
            self.assertEqual((f["playing"], f["gz_now"]), ("1", "1003"))
            end1 = int(f["until_us"])
            f = r.command("gyro -2 600000").values
            self.assertEqual((f["playing"], f["pushed_lsb_us"]), ("2", str(1000 * 300000 - 2 * 600000)))
            self.assertEqual(f["gz_now"], "1001")          # both at once
            end2 = int(f["until_us"])
            self.assertGreater(end2, end1)
            self.assertEqual(gz(), "03e9")
            while int(r.command("time").values["t_us"]) <= end1:
                time.sleep(0.01)
            self.assertEqual(gz(), "0001")                 # the first has played: 3 - 2
            while int(r.command("time").values["t_us"]) <= end2:
                time.sleep(0.01)
            self.assertEqual(gz(), "0003")                 # played out: the value of `imu` again
            self.assertEqual(r.command("gyro").values["playing"], "0")
            r.command("gyro 32767 5000000").line
            self.assertEqual(gz(), "7fff")                 # the sum clips at the part's range
            self.assertEqual(r.command("gyro clear").line, "ok gyro clear")
            self.assertEqual(gz(), "0003")
            for _ in range(64):
                r.command("gyro 1 1000000").line
            self.assertTrue(r.request("gyro 1 1000000").startswith("err range gyro queue full"))

    def test_queued_gyro_segments_play_one_after_another(self):
        """`gyro GZ US queue` starts when the last segment playing ends (now, if none plays): the world's segments,
        one a poll, follow each other as the body's rate did, never overlapping (twice the rate) nor leaving holes."""
        with start("probe") as r:
            r.port.line()
            r.command("imu 0 0 16384 0 0 3 0").line
            r.ask("i")                                     # wakes the part
            gz = lambda: r.ask("i").split("data=")[1][24:28]
            f = r.command("gyro 1000 300000 queue").values
            self.assertEqual((f["playing"], f["gz_now"]), ("1", "1003"))  # none playing: from now
            end1 = int(f["until_us"])
            f = r.command("gyro -2 600000 queue").values
            self.assertEqual(f["gz_now"], "1003")          # not yet: after the first
            self.assertEqual(int(f["until_us"]), end1 + 600000)
            self.assertEqual(f["pushed_lsb_us"], str(1000 * 300000 - 2 * 600000))
            while int(r.command("time").values["t_us"]) <= end1:
                time.sleep(0.01)
            self.assertEqual(gz(), "0001")                 # the second plays: 3 - 2
            while int(r.command("time").values["t_us"]) <= end1 + 600000:
                time.sleep(0.01)
            self.assertEqual(gz(), "0003")
            self.assertTrue(r.request("gyro 1 2 later").startswith("err syntax"))

    def test_gyro_errors_offset_and_white_noise_per_sample(self):
        """`gyro_errors ZRO SIGMA SEED` (1/1000 LSB): the part's zero-rate offset on every sample of the z rate, and
        white noise of SIGMA per 125 us sample (8 kHz, DLPF_CFG 0), seeded; the other registers keep their value."""
        with start("probe") as r:
            r.port.line()
            r.command("imu 0 0 16384 0 0 3 0").line
            r.ask("i")                                     # wakes the part
            raw = lambda: r.ask("i").split("data=")[1]
            gz = lambda: int.from_bytes(bytes.fromhex(raw()[24:28]), "big", signed=True)
            f = r.command("gyro_errors").values
            self.assertEqual((f["zro_mlsb"], f["sigma_mlsb"], f["sample_us"], f["dlpf_cfg"]), ("0", "0", "125", "0"))
            r.command("gyro_errors -7400 0 5").line        # -7.4 LSB: whole LSB in the register
            self.assertEqual(gz(), 3 - 7)
            r.command("gyro_errors 0 40000 5").line         # 40 LSB a sample
            reads = [gz() - 3 for _ in range(120)]
            mean = sum(reads) / len(reads)
            sd = (sum((v - mean) ** 2 for v in reads) / (len(reads) - 1)) ** 0.5
            self.assertLess(abs(mean), 4 * 40 / len(reads) ** 0.5)
            self.assertAlmostEqual(sd, 40, delta=10)
            self.assertGreater(len(set(reads)), 40)        # a new sample every read (reads are ms apart)
            self.assertEqual(raw()[:24], "000000004000000000000000")   # the others untouched
            f = r.command("gyro_errors 1000 0").values      # no seed: kept
            self.assertEqual((f["zro_mlsb"], f["seed"]), ("1000", "5"))
            self.assertEqual(gz(), 4)


class Servo(unittest.TestCase):
    def test_trace(self):
        with start("servo_pulses") as r:
            r.port.line()
            while int(r.command("time").values["t_us"]) < 300000:
                time.sleep(0.02)
            first = r.command("servo trace").line
            pulses = first.split()[6:]
            self.assertGreater(len(pulses), 40)
            widths = {0: 1500, 1: 1200, 2: 1800, 3: 2600}
            for p in pulses:
                ch, t, w, per, fl = p.split(",")
                self.assertEqual(int(w), widths[int(ch)], p)
                self.assertIn(int(per), (0, 20000, 20001), p)
                self.assertEqual(fl, "pH" if ch == "3" else "p", p)
            seen = [int(p.split(",")[1]) for p in pulses]
            nxt = fields(first)["next"]
            self.assertEqual(int(nxt), seen[-1])
            r.command("fault servo_unpowered on").line
            time.sleep(0.1)
            more = r.command("servo trace since " + nxt).line
            later = more.split()[6:]
            self.assertTrue(later)
            ts = [int(p.split(",")[1]) for p in later]
            self.assertGreater(ts[0], seen[-1])            # incremental: nothing twice
            self.assertLess(ts[0] - seen[-1], 20100)       # and nothing skipped
            self.assertEqual(ts, sorted(ts))
            self.assertTrue(later[-1].split(",")[4].startswith("u"))
            self.assertEqual(fields(more)["lost"], "0")
            self.assertIn(" 2:1800:", r.command("servo").line)

    def test_ring_overflow_reports_a_gap(self):
        with start("servo_pulses", "--trace", "16") as r:
            r.port.line()
            while int(r.command("time").values["t_us"]) < 300000:
                time.sleep(0.02)
            rep = r.command("servo trace since 0").line
            self.assertEqual(fields(rep)["lost"], "1")
            self.assertEqual(fields(rep)["n"], "16")


class Cpu(unittest.TestCase):
    def test_stack_watchdog_crash_reset(self):
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.ask("m"), "mcusr 01")           # power-on reset
            f0 = int(r.command("stack").values["free"])
            self.assertEqual(r.ask("s"), "stack 210 done")
            f1 = int(r.command("stack").values["free"])
            self.assertGreater(f0 - f1, 400)                   # 21 frames of >20 bytes
            self.assertEqual(r.ask("w"), "wdt")
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.wait_event("reset")["cause"], "watchdog")
            self.assertEqual(r.ask("m"), "mcusr 08")           # WDRF
            self.assertEqual(r.ask("W"), "wdt irq")            # interrupt-and-reset mode, as the firmware uses
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.wait_event("reset")["cause"], "watchdog")
            self.assertEqual(r.ask("n"), "wdt irqs 1")         # first timeout interrupts, the second resets
            self.assertGreater(int(r.command("stack").values["free"]), f1)   # repainted at the reset
            self.assertEqual(r.ask("j"), "jump")
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.wait_event("reset")["cause"], "jump0")
            self.assertEqual(r.ask("m"), "mcusr 00")
            self.assertEqual(r.ask("c"), "sleep")
            self.assertEqual(r.wait_event("crash")["reason"], "done")
            t1 = r.command("time").line
            time.sleep(0.1)
            self.assertEqual(r.command("time").line, t1)                # the core stays stopped
            r.command("reset").line
            self.assertEqual(r.wait_event("reset")["cause"], "command")
            self.assertEqual(r.port.line(), "probe")


class Lease(unittest.TestCase):
    def test_simulated_time_waits_for_the_lease_to_be_renewed(self):
        """`lease US`: simulated time runs at most US past the last `servo trace` (the world's poll), then stands
        still until the next one, and goes on from there; `lease 0` lets it run free again."""
        with start("probe") as r:                            # free-running: as fast as the host allows
            r.port.line()
            self.assertEqual(r.command("lease").values["lease_us"], "0")
            self.assertEqual(r.command("lease 50000").line, "ok lease_us=50000")
            r.command("servo trace").line                    # a poll: the lease runs 50 ms from now
            t0 = int(r.command("time").values["t_us"])
            time.sleep(0.3)                                  # free-running, the core would be seconds on by now
            t1 = int(r.command("time").values["t_us"])
            self.assertLessEqual(t1 - t0, 50000 + 1000)      # one slice (1 ms) may overrun the lease
            self.assertEqual(int(r.command("time").values["t_us"]), t1)   # and it stands still
            f = r.command("lease").values
            self.assertGreaterEqual(int(f["stalls"]), 1)
            r.command("servo trace").line                    # renewed: another 50 ms, no more
            time.sleep(0.2)
            t2 = int(r.command("time").values["t_us"])
            self.assertGreater(t2, t1)
            self.assertLessEqual(t2 - t1, 50000 + 2000)
            self.assertEqual(r.command("ping").line, "ok pong")  # the channel serves while time stands still
            r.command("lease 0").line
            time.sleep(0.2)
            self.assertGreater(int(r.command("time").values["t_us"]) - t2, 100000)      # free again


class Clock(unittest.TestCase):
    """Simulated time counts the time before an AVR reset once (simavr 1.6's avr_reset keeps avr->cycle)."""

    def reset_after_a_minute(self, r, how):
        r.port.write(b"z")                                   # a minute of uptime (idle sleep: cheap in wall time)
        self.assertEqual(r.port.line(30), "up 60 s")
        r.command("speed 1").line                                    # paced: a clock that jumped would stall the core
        before = int(r.command("time").values["t_us"])
        self.assertGreaterEqual(before, 60000000)
        how()
        event = r.wait_event("reset", timeout=5)
        t_reset = int(event["t_us"])
        self.assertEqual(r.port.line(5), "probe")           # the program runs again at once
        back = int(r.command("time").values["t_us"])
        self.assertLess(t_reset - before, 100000, "the reset's time counts the minute twice")
        self.assertLess(back - before, 1000000, "not back within a second of simulated time")
        return event, back - before

    def test_reset_after_a_minute_of_uptime(self):
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(self.reset_after_a_minute(r, lambda: r.command("reset"))[0]["cause"], "command")
            r.command("speed 0").line
            event, _ = self.reset_after_a_minute(r, lambda: self.assertEqual(r.ask("w"), "wdt"))
            self.assertEqual(event["cause"], "watchdog")
            self.assertEqual(r.ask("m"), "mcusr 08")

def hex_image(name):
    """{address: byte} of an Intel HEX file (data records, 16-bit addresses: enough for the test programs)."""
    data = {}
    with open(os.path.join(PROGRAMS, name + ".hex")) as f:
        for line in f:
            b = bytes.fromhex(line.strip()[1:])
            if b[3] == 0:
                at = b[1] << 8 | b[2]
                for i, v in enumerate(b[4:4 + b[0]]):
                    data[at + i] = v
    return data


def hex_record(addr, rtype, payload):
    body = bytes([len(payload), addr >> 8, addr & 0xFF, rtype]) + payload
    return ":" + (body + bytes([(-sum(body)) & 0xFF])).hex().upper()


class Flash(unittest.TestCase):
    """Programming the flash as a bootloader would: images checked before anything changes, RESET held/let go."""

    def write_hex(self, text, mode="w"):
        f = tempfile.NamedTemporaryFile(mode, suffix=".hex", delete=False)
        f.write(text)
        f.close()
        self.addCleanup(os.unlink, f.name)
        return f.name

    def test_load_a_new_image_and_read_it_back(self):
        image = hex_image("servo_pulses")
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            info = r.command("flash").values
            self.assertEqual((info["app_bytes"], info["flash_bytes"], info["page_bytes"]), ("28672", "32768", "128"))
            rep = r.command("flash_load " + os.path.join(PROGRAMS, "servo_pulses.hex")).line
            f = fields(rep)
            self.assertEqual(int(f["bytes"]), len(image))
            self.assertEqual(int(f["end"], 16), max(image) + 1)
            self.assertEqual(r.wait_event("reset")["cause"], "flash")
            self.assertEqual(r.port.line(), "servo_pulses")          # the new program runs
            end = max(image) + 1
            got = bytes.fromhex(r.command("flash_read 0 %d" % (end + 16)).line.split()[-1])
            self.assertEqual(got[:end], bytes(image.get(a, 0xFF) for a in range(end)))
            self.assertEqual(got[end:], b"\xff" * 16)                # the old program's tail is erased
            self.assertEqual(int(r.command("flash").values["crc32"], 16), int(f["crc32"], 16))
            self.assertEqual(r.command("flash").values["image"], "servo_pulses.hex")
            time.sleep(0.2)
            self.assertTrue(r.command("servo trace").line.split()[6:])       # and pulses its servos
            self.assertEqual(r.command("stack").values["heap_start"], "unknown")
            self.assertGreater(int(r.command("stack").values["free"]), 1000)

    def test_bad_images_are_refused_and_the_old_program_keeps_running(self):
        with open(os.path.join(PROGRAMS, "servo_pulses.hex")) as f:
            good = f.read().splitlines()
        eof = hex_record(0, 1, b"")
        flipped = good[2][:-2] + "%02X" % ((int(good[2][-2:], 16) + 1) & 0xFF)
        cases = {
            "checksum": "\n".join(good[:2] + [flipped] + good[3:]) + "\n",
            "not a hex byte": "\n".join(good[:2] + [good[2][:5] + "zz" + good[2][7:]] + good[3:]) + "\n",
            "no ':'": "\n".join(good[:2] + ["garbage"] + good[3:]) + "\n",
            "byte count": "\n".join(good[:2] + [good[2][:-4] + good[2][-2:]] + good[3:]) + "\n",
            "cut short": "\n".join(good[:-1][:10]) + "\n",
            "after the end-of-file": "\n".join(good + [good[1]]) + "\n",
            "application section": "\n".join([hex_record(0x6FF8, 0, bytes(16)), eof]) + "\n",
            "type": "\n".join([hex_record(0, 0x07, b"\x00"), eof]) + "\n",
            "empty image": eof + "\n",
        }
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            crc = r.command("flash").values["crc32"]
            for why, text in cases.items():
                rep = r.request("flash_load " + self.write_hex(text))
                self.assertTrue(rep.startswith("err image "), (why, rep))
                self.assertIn(why, rep)
            rep = r.request("flash_load " + self.write_hex(b"\x0c\x94\x00\x00" * 64, "wb"))
            self.assertTrue(rep.startswith("err image ") and "binary" in rep, rep)
            self.assertTrue(r.request("flash_load /nonexistent/x.hex").startswith("err io cannot open"))
            self.assertEqual(r.command("flash").values["crc32"], crc)   # nothing written
            self.assertEqual(r.ask("m"), "mcusr 01")                   # the old program, never reset
            self.assertEqual(r.resets(), [])

    def test_a_bootloader_session_hold_erase_write_verify_release(self):
        image = hex_image("servo_pulses")
        end = max(image) + 1
        data = bytes(image.get(a, 0xFF) for a in range(end))
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            for line in ("flash_write 0 00", "flash_erase", "release"):
                self.assertTrue(r.request(line).startswith("err state"), line)
            self.assertEqual(r.command("hold").line, "ok hold")
            self.assertEqual(r.wait_event("reset")["cause"], "hold")
            self.assertTrue(r.request("hold").startswith("err state"))
            self.assertTrue(r.request("reset").startswith("err state"))
            t0 = int(r.command("time").values["t_us"])
            time.sleep(0.2)
            t1 = int(r.command("time").values["t_us"])
            self.assertGreater(t1 - t0, 100000)                       # held: time goes on (wall pace when free)
            self.assertIn("held=1", r.command("cpu").line)
            self.assertEqual(r.command("flash_erase").line, "ok flash_erase bytes=28672")
            self.assertEqual(r.command("flash_read 0 4").line, "ok flash_read addr=0x0000 n=4 ffffffff")
            for at in range(0, end, 64):                              # a page is two lines of 64 bytes
                r.command("flash_write %d %s" % (at, data[at:at + 64].hex()))
            self.assertEqual(bytes.fromhex(r.command("flash_read 0 %d" % end).line.split()[-1]), data)
            self.assertTrue(r.request("flash_write 28671 0000").startswith("err range"))   # into the boot section
            self.assertTrue(r.request("flash_write 28672 00").startswith("err range"))
            self.assertTrue(r.request("flash_write 0 0g").startswith("err range"))
            r.command("flash_write %d 0f" % end).line                            # programming clears bits only:
            r.command("flash_write %d f1" % end).line
            self.assertEqual(r.command("flash_read %d 1" % end).line.split()[-1], "01")
            self.assertTrue(r.request("flash_read 32767 2").startswith("err range"))
            self.assertEqual(r.command("release").line, "ok release")
            self.assertEqual(r.wait_event("reset")["cause"], "external")
            self.assertEqual(r.port.line(), "servo_pulses")            # the new program starts
            self.assertEqual(r.command("cpu").line.split()[-1], "held=0")

    def test_release_sets_extrf_and_help_lists_every_command(self):
        with start("probe") as r:
            self.assertEqual(r.port.line(), "probe")
            r.command("hold").line
            r.command("release").line
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.ask("m"), "mcusr 02")                   # EXTRF: the RESET pin
            r.command("reset").line
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.ask("m"), "mcusr 01")                   # `reset` is power-on-like: PORF
            r.command("flash_load " + os.path.join(PROGRAMS, "probe.hex"))
            self.assertEqual(r.port.line(), "probe")
            self.assertEqual(r.ask("m"), "mcusr 02")                   # run-avrdude pulses RESET: EXTRF
            r.command("hold")
            self.assertEqual(r.command("flash_load " + os.path.join(PROGRAMS, "servo_pulses.hex")).values["held"], "1")
            time.sleep(0.1)
            self.assertEqual(r.command("servo trace").values["n"], "0")   # held: the new image waits
            r.command("release")
            self.assertEqual(r.port.line(), "servo_pulses")
            names = r.command("help").line.split()[2:]
            for name in ("flash", "flash_load", "flash_read", "flash_write", "flash_erase", "hold", "release",
                         "reset", "ranges", "quit"):
                self.assertIn(name, names)
            self.assertIn(" ".join(names), r.request("bogus"))              # the unknown-command list is the same
            self.assertEqual(r.command("help flash_read").line, "ok help flash_read usage: flash_read ADDR LEN")


class Speed(unittest.TestCase):
    def test_ratio_reported(self):
        with start("servo_pulses") as r:
            time.sleep(0.3)
            f = r.command("speed").values
            self.assertEqual(f["target"], "0")
            self.assertGreater(float(f["total_ratio"]), 0)
            r.command("speed 1").line
            self.assertEqual(r.command("speed").values["target"], "1")

    def test_paced_never_runs_ahead(self):
        with start("servo_pulses", speed=1, timeout=20) as r:
            time.sleep(0.5)
            f = r.command("speed").values
            self.assertLessEqual(int(f["sim_us"]), int(f["wall_us"]) + 20000)


def main():
    global RIG, PROGRAMS
    logging.getLogger("isas_crawler.twin.rig").setLevel(logging.ERROR)   # resets are what these tests make
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default=RIG)
    ap.add_argument("--programs", default=PROGRAMS)
    args, rest = ap.parse_known_args()
    RIG, PROGRAMS = args.rig, args.programs
    unittest.main(argv=[sys.argv[0], *rest], verbosity=2)


if __name__ == "__main__":
    main()
