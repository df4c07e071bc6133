"""Hardware-in-the-loop fixtures: the real firmware ELF in the hil rig behind the twin's emulated Yún Linux side.

Needs .pio/build/yun_debian/firmware.elf and build/hil/crawler-rig (`make test` builds both); without them every
test fails with a message naming the missing file (ISAS_HIL_FIRMWARE picks another ELF). ISAS_HIL_SPEED sets the rig's pacing (default 2: the firmware's
timeouts still mean what they mean, in simulated time, and the suite runs faster than wall-clock pacing).
Every twin is stopped by its fixture; the suite leaves no process behind. The lowest stack headroom seen is written
to out/hil/stack.json for `make bench`.
"""

import json

import pytest

from hil_helpers import STACK, STACK_FILE, close_twin, make_twin


@pytest.fixture(scope="session")
def twin():
    """One twin shared by the tests that leave it as they found it (faults off, pose at the scene's start)."""
    made = make_twin()
    yield made
    close_twin(made)


@pytest.fixture
def fresh_twin():
    """A twin of the test's own, for tests that break things (link faults, console mode)."""
    made = []

    def factory(**kwargs):
        made.append(make_twin(**kwargs))
        return made[-1]

    yield factory
    for item in made:
        close_twin(item)


@pytest.fixture
def clean(twin):
    """Puts the shared twin back: faults off, pose at the start (ranges pushed again)."""
    yield twin
    for name, on in twin.rig.faults().items():
        if on:
            twin.rig.fault(name, False)
    twin.world.set_pose(twin.world.scene.start)
    twin.world.release_imu()


def pytest_sessionfinish(session, exitstatus):
    if STACK["twins"]:
        STACK_FILE.parent.mkdir(parents=True, exist_ok=True)
        STACK_FILE.write_text(json.dumps(STACK, indent=2) + "\n")
