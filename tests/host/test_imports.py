"""The import graph: a plain REST or serial client loads no numerical or plotting library, and the bridge daemon's
process (python -m isas_crawler.twin.bridge, started on the twin's tty) loads no numpy."""
import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "numba", "llvmlite", "matplotlib", "cv2", "scipy")


def loaded_after(code):
    """The heavy top-level modules in sys.modules after running code in a fresh interpreter."""
    probe = code + f"\nimport json, sys\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", [
    "from isas_crawler import Crawler",
    "import isas_crawler",
    "from isas_crawler import Crawler, CrawlerError, SonarReading, Status, limits, protocol",
    "from isas_crawler.transport import open_transport\nfrom isas_crawler.transport import rest, serial",
])
def test_a_client_loads_no_numerical_library(code):
    assert loaded_after(code) == []


def test_the_bridge_daemon_loads_no_numpy():
    # runpy imports the package and then runs the module as __main__: that is `python -m isas_crawler.twin.bridge`
    code = ("import runpy, sys\nsys.argv = ['bridge', '--help']\n"
            "try:\n    runpy.run_module('isas_crawler.twin.bridge', run_name='__main__')\n"
            "except SystemExit:\n    pass")
    assert loaded_after(code) == []


def test_the_simulator_is_still_one_attribute_away():
    assert "numpy" in loaded_after("import isas_crawler\nisas_crawler.SimCrawler")


def test_the_command_line_starts_without_numpy():
    # every `crawler …` builds the whole parser first: `crawler call` and `crawler status` must wait for none of them
    assert loaded_after("from isas_crawler import cli\ncli.build_parser()") == []
    assert loaded_after("from isas_crawler import cli\ncli.build_parser().parse_args(['status', 'twin-url'])") == []


def test_the_lazy_options_still_show_and_take_their_values(capsys):
    # --physics-off lists physics.EFFECTS and --distances defaults to calibrate.REPORT_DISTANCES, both read late
    from isas_crawler import cli
    from isas_crawler.calibrate import REPORT_DISTANCES
    from isas_crawler.physics import EFFECTS
    parser = cli.build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["sim", "--help"])
    shown = " ".join(capsys.readouterr().out.split())
    assert f"switch physical effects off one at a time: {', '.join(EFFECTS)}" in shown
    assert parser.parse_args(["sim", "--physics-off", "ghosts,slips"]).physics_off == "ghosts,slips"
    sonar = ["calibrate", "sonar", "--target", "sim"]
    assert parser.parse_args(sonar).distances is None              # cmd_calibrate_sonar then takes the report's
    assert parser.parse_args(sonar + ["--distances", "0.1,0.5"]).distances == [0.1, 0.5]
    assert REPORT_DISTANCES[0] == 0.02 and REPORT_DISTANCES[-1] == 2.0
