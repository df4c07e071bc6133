"""What the controller drives: a SimCrawler, the digital twin over REST, or a robot at a URL (REST or USB).

Each opener returns a `Target`: the crawler, where the true pose comes from (None for a real robot), and how to
close it. The twin opener checks for the firmware ELF and the rig first, so a missing build fails with the make
target to run instead of a stack trace.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..checkout import FIRMWARE_ELF as DEFAULT_ELF, RIG_BINARY as DEFAULT_RIG

# Seconds per reply from the twin (a MOVE gets twice its gait on top, Crawler.gait_time_factor), not the robot's 5:
# the twin's simulated time runs at its speed only while the host has the cycles, and on a loaded 2-core host the
# rig ran at a third of real time, so a 3.8 s gait took more than the robot's 12.6 s (a demo stopped at step 28)
TWIN_REPLY_TIMEOUT_S = 30.0


class TargetError(RuntimeError):
    """A target that cannot be opened; the message says what to do."""


@dataclass
class Target:
    kind: str                           # "sim", "twin" or "robot"
    crawler: object
    truth: Callable | None              # () -> true pose [x, y, θ], or None: no ground truth
    description: str
    closers: list = field(default_factory=list)

    def close(self) -> None:
        errors = []
        for close in reversed(self.closers):
            try:
                close()
            except Exception as e:  # close everything, report the first failure after
                errors.append(e)
        self.closers.clear()
        if errors:
            raise errors[0]


def open_sim(scene, seed=0, calibration=None, log=None) -> Target:
    from ..sim import SimCrawler
    crawler = SimCrawler(scene, seed=seed, calibration=calibration, log=log)
    return Target("sim", crawler, lambda: crawler.true_pose, f"simulated crawler in scene {scene.name!r}",
                  [crawler.close])


def check_twin_parts(firmware=None, rig=None) -> tuple[Path, Path]:
    """The ELF and the rig binary, or TargetError naming the make target that builds the missing one."""
    elf = Path(firmware) if firmware else DEFAULT_ELF
    rig_bin = Path(rig) if rig else DEFAULT_RIG
    missing = []
    if not elf.is_file():
        missing.append(f"the firmware ELF {elf} (build it: `make build`)")
    if not rig_bin.is_file():
        missing.append(f"the hil rig {rig_bin} (build it: `make rig`)")
    if missing:
        raise TargetError("the twin cannot start: missing " + " and ".join(missing) +
                          "; `make demo` builds both")
    return elf, rig_bin


def open_twin(scene, seed=0, speed=1.0, firmware=None, rig=None, calibration=None, log=None,
              start_timeout=30.0, physics=None) -> Target:
    """Start the twin in `scene` (the real ELF in simavr behind the emulated Yún) and connect over REST."""
    from ..robot import Crawler
    from ..twin import Twin, TwinError
    elf, rig_bin = check_twin_parts(firmware, rig)
    twin = Twin(scene, firmware=elf, rig_binary=rig_bin, speed=speed, seed=seed, start_timeout=start_timeout,
                physics=physics)
    try:
        twin.start()
    except TwinError as e:
        raise TargetError(f"the twin did not start: {e}") from e
    try:
        password = twin.auth[1] if twin.auth else None
        crawler = Crawler.connect(twin.url, password=password, calibration=calibration, log=log,
                                  timeout=TWIN_REPLY_TIMEOUT_S)
    except Exception:
        twin.stop()
        raise
    world = twin.world

    def truth():
        # the REST reply comes when the gait is done; the world may still be taking the last pulses and, once the
        # servos rest (in simulated time), drawing the motion's walking errors
        try:
            return world.wait_rest(timeout=TWIN_REPLY_TIMEOUT_S)
        except TimeoutError:
            return world.true_pose  # still moving: take the pose as it is (the error then shows it)

    t = Target("twin", crawler, truth, f"digital twin at {twin.url} ({elf.name}, scene {scene.name!r})",
               [twin.stop, crawler.close])
    t.twin = twin
    return t


def open_url(url, password=None, calibration=None, log=None, timeout=5.0) -> Target:
    """A crawler at a URL (http://HOST[:PORT] or serial://DEV): a real robot, so no true route."""
    from ..robot import Crawler
    crawler = Crawler.connect(url, password=password, timeout=timeout, calibration=calibration, log=log)
    return Target("robot", crawler, None, f"crawler at {url} (no ground truth: no true route)", [crawler.close])


def open_replay(log_path, calibration=None) -> tuple[Target, object, tuple]:
    """A recorded run as a target: its motions replay in order with the scans that followed them.
    Returns (target, the log's scene or None, its start pose)."""
    from ..runs.headless import open_log
    crawler, scene, start = open_log(log_path, calibration)
    truth = crawler.true_pose if crawler.has_truth else None
    what = "" if truth else " (no true route in the log)"
    return Target("replay", crawler, truth, f"replay of {log_path}, {len(crawler.motions)} motions{what}"), scene, start
