#!/usr/bin/env python3
"""Run the project's test suites in order and print one summary line per suite (called by `make test`).

    tools/run_suites.py [SUITE ...]     suites: native, build, host, fuzz, rig, hil (default: all, in that order)

Every suite runs even if an earlier one failed, so one run shows everything that is wrong. Each suite's own
output streams through; the summary at the end says how many tests each ran. The exit status is non-zero if
any suite failed.

The host suite's numba kernels are compiled once, beside the first suites (NumbaWarmUp); it then runs on pytest-xdist, one worker per core
(at most 4; ISAS_TEST_WORKERS=N sets it, 1 runs it in one process).
"""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV_BIN = ROOT / ".venv" / "bin"
ENV = dict(os.environ,
           PLATFORMIO_CORE_DIR=str(ROOT / ".platformio"),
           PLATFORMIO_SETTING_ENABLE_TELEMETRY="No",
           PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL="3650",
           PYTHONUNBUFFERED="1")


def offline():
    """Prefix that runs a command with no network at all (a fresh network namespace), where we may make one.

    PlatformIO must never need its registry; running it cut off proves that on every `make test`.
    """
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True)
    return ["unshare", "-n"] if probe.returncode == 0 else []


OFFLINE = offline()


def run(cmd):
    """Run cmd in the repository root, stream its output, return (exit code, full output)."""
    print("$ " + " ".join(cmd), flush=True)
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in proc.stdout:
        sys.stdout.write(line)
        lines.append(line)
    return proc.wait(), "".join(lines)


def count(pattern, text):
    found = re.findall(pattern, text)
    return int(found[-1]) if found else 0


def pio_counts(text):
    # "==== 42 test cases: 41 succeeded, 1 failed in 00:00:05 ===="
    m = re.findall(r"(\d+) test cases: (.*?) in ", text)
    if not m:
        return 0, 0
    total, detail = m[-1]
    failed = count(r"(\d+) failed", detail) + count(r"(\d+) errored", detail)
    return int(total) - failed, failed


def pytest_counts(text):
    tail = text.strip().splitlines()[-1] if text.strip() else ""
    return (count(r"(\d+) passed", tail),
            count(r"(\d+) failed", tail) + count(r"(\d+) error", tail))


def suite_native():
    rc, out = run(OFFLINE + [str(VENV_BIN / "pio"), "test", "-e", "native"])
    passed, failed = pio_counts(out)
    return rc, passed, failed, "GoogleTest cases, ASan+UBSan (pio test -e native" + (", no network)" if OFFLINE else ")")


def suite_build():
    rc, out = run(OFFLINE + [str(VENV_BIN / "pio"), "run", "-e", "yun_debian"])
    if rc != 0:
        return rc, 0, 1, "firmware build failed"
    rc, out = run([sys.executable, str(ROOT / "tools" / "firmware_size.py")])
    sizes = "; ".join(line.split(":", 1)[0].replace("firmware ", "").strip() + " " +
                      line.split(":", 1)[1].split("(")[0].strip()
                      for line in out.splitlines() if line.startswith("firmware "))
    if rc != 0:
        return rc, 0, 1, f"firmware over its size limit ({sizes})"
    # The code sections' order (firmware/link_order.txt): stale when a short search finds calls it could make short.
    rc, _ = run([sys.executable, str(ROOT / "tools" / "link_order.py"), "--check"])
    if rc != 0:
        return rc, 0, 1, f"firmware/link_order.txt is stale: run tools/link_order.py --write, build again ({sizes})"
    # The rig (C, on libsimavr) is built here too: host tests of the twin's start-up look for it.
    rc, _ = run(["make", "-s", "-C", str(ROOT / "tools" / "hil")])
    where = ", no network" if OFFLINE else ""
    return rc, 3 * int(rc == 0), int(rc != 0), f"yun_debian build{where} + size budget ({sizes}) + link order + rig build"


def workers():
    """pytest-xdist workers for the host suite: $ISAS_TEST_WORKERS, else one per core up to 4 (0 or 1: no xdist)."""
    wanted = os.environ.get("ISAS_TEST_WORKERS")
    return int(wanted) if wanted else min(os.cpu_count() or 1, 4)


def pytest_suite(path, what, extra=()):
    files = list((ROOT / path).glob("**/test_*.py"))
    if not files:
        return 0, 0, 0, f"{what}: no test files yet"
    rc, out = run([str(VENV_BIN / "pytest"), "-q", "-p", "no:cacheprovider", *extra, path])
    passed, failed = pytest_counts(out)
    if rc == 5:  # pytest: no tests collected
        return 1, 0, 1, f"{what}: no tests collected"
    return rc, passed, failed, what


class NumbaWarmUp:
    """Compile the numba kernels into their cache (cache=True: __pycache__ beside the sources) for the host suite:
    a tiny `crawler sim` (acoustics, FastSLAM) and a tiny `crawler dataset run` (the laser's proposal, growing
    grids), side by side. The suite's workers and the processes its tests start then load the kernels instead of
    each compiling them again (cold, that was most of the suite's time: about 40 s of CPU per path).

    main() starts it before the first suite: the native and build suites leave a core idle for much of their time
    (compile steps that wait for one another, the test programs' runs, the LTO link), and the warm-up fills it."""

    def __init__(self):
        self.out = ROOT / "build" / "numba-warm-up"
        self.out.mkdir(parents=True, exist_ok=True)
        crawler = str(VENV_BIN / "crawler")
        self.commands = [[crawler, "sim", "--particles", "4", "--steps", "2", "--out", str(self.out / "sim")],
                         [crawler, "dataset", "run", str(ROOT / "tests" / "host" / "data" / "intel-excerpt.clf"),
                          "--particles", "2", "--out", str(self.out / "dataset")]]
        self.t0 = time.monotonic()
        self.logs = [open(self.out / f"{i}.log", "w") for i in range(len(self.commands))]
        self.procs = [subprocess.Popen(c, cwd=ROOT, env=ENV, stdout=log, stderr=subprocess.STDOUT)
                      for c, log in zip(self.commands, self.logs)]

    def wait(self):
        print("$ (numba warm-up) " + " & ".join(" ".join(c[1:3]) for c in self.commands), flush=True)
        for c, proc, log in zip(self.commands, self.procs, self.logs):
            code = proc.wait()
            log.close()
            if code:  # not a failure of its own: the tests that take this path fail and say why
                print(f"numba warm-up: {' '.join(c[1:3])} exited {code} (see {log.name})", flush=True)
        print(f"numba warm-up: done {time.monotonic() - self.t0:.1f} s after it started", flush=True)


WARM_UP = []    # the NumbaWarmUp main() started, if it runs the host suite


def suite_host():
    (WARM_UP or [NumbaWarmUp()])[0].wait()
    n = workers()
    if n < 2:
        return pytest_suite("tests/host", "host SDK, SLAM and GUI tests (pytest)")
    # --dist worksteal: an idle worker takes tests queued for the other (test_demo's long runs would otherwise
    # end the suite on one worker); a module fixture is then made at most once per worker
    return pytest_suite("tests/host", f"host SDK, SLAM and GUI tests (pytest, {n} workers)",
                        ["-n", str(n), "--dist", "worksteal"])


def suite_fuzz():
    # The two parsers against each other (pytest), then each libFuzzer target briefly over its committed corpus
    # (tests/fuzz/Makefile; `make fuzz` runs them longer).
    rc_diff, out = run([str(VENV_BIN / "pytest"), "-q", "-p", "no:cacheprovider", "tests/fuzz"])
    passed, failed = pytest_counts(out)
    rc_lib, out = run(["make", "-s", "-C", str(ROOT / "tests" / "fuzz"), "check"])
    fuzzed = len(re.findall(r"^fuzz: \S+ ok:", out, re.M))
    broken = len(re.findall(r"^fuzz: \S+ FAILED", out, re.M)) + int(rc_lib != 0 and "FAILED" not in out)
    runs = sum(int(n) for n in re.findall(r"^fuzz: \S+ ok: (\d+) runs", out, re.M))
    return (rc_diff or rc_lib, passed + fuzzed, failed + broken,
            f"differential (pytest): firmware vs SDK parser, native fake Bridge vs twin/bridge.py; libFuzzer parser/Bridge decoder, {runs} runs, ASan+UBSan")


def suite_rig():
    # The rig's own tests (unittest): its parts against small AVR programs, before the twin uses it.
    rc, out = run(["make", "-s", "-C", str(ROOT / "tools" / "hil"), "check"])
    ran = count(r"Ran (\d+) tests?", out)
    failed = count(r"failures=(\d+)", out) + count(r"errors=(\d+)", out)
    return rc, ran - failed, failed, "simavr rig parts: muxes, sonars, servos, IMU, UART, EEPROM (unittest)"


def suite_hil():
    return pytest_suite("tests/hil", "twin / hardware-in-the-loop tests on the real ELF (pytest, simavr)")


SUITES = {"native": suite_native, "build": suite_build, "host": suite_host, "fuzz": suite_fuzz, "rig": suite_rig,
          "hil": suite_hil}


def main(argv):
    names = argv or list(SUITES)
    if "host" in names:
        WARM_UP.append(NumbaWarmUp())
    results = []
    for name in names:
        print(f"\n===== suite {name} =====", flush=True)
        t0 = time.monotonic()
        rc, passed, failed, what = SUITES[name]()
        if rc != 0 and failed == 0:
            failed = 1  # a suite that failed without counting a failure still failed
        results.append((name, rc, passed, failed, what, time.monotonic() - t0))
    print("\n===== summary =====")
    for name, rc, passed, failed, what, secs in results:
        status = "ok  " if rc == 0 else "FAIL"
        print(f"{status} {name:7s} {passed:5d} passed {failed:3d} failed {secs:7.1f} s  {what}")
    total_passed = sum(r[2] for r in results)
    total_failed = sum(r[3] for r in results)
    print(f"total: {total_passed} passed, {total_failed} failed")
    return 0 if all(r[1] == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
