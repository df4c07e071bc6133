"""The project's own tooling: the bootstrap's no-op and non-root paths, the generated error and limits tables."""
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_error_tables_are_generated_from_errors_csv():
    # The firmware header and the SDK module must be exactly what tools/gen_errors.py makes of docs/errors.csv.
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_errors.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_limits_module_is_generated_from_config_h():
    # The SDK's limits must be exactly what tools/gen_limits.py makes of firmware/include/config.h.
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_limits.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_the_board_file_takes_its_sizes_from_config_h():
    # PlatformIO's board file (JSON, read by the offline platform) cannot include config.h: its flash and RAM
    # sizes must be config.h's, the one place they are set.
    import json
    from isas_crawler import limits
    board = json.loads((ROOT / "tools" / "platformio" / "avr-debian" / "boards" / "yun.json").read_text())
    assert (board["upload"]["maximum_size"], board["upload"]["maximum_ram_size"]) == (limits.APP_SECTION_BYTES,
                                                                                       limits.RAM_BYTES)


def test_limits_generator_reads_every_kind_of_define():
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import gen_limits
    finally:
        sys.path.pop(0)
    text = ('#define A 12\n#define B 0x68 /* hex */\n#define C 343000UL /* suffix */\n#define D (-20)\n'
            '#define E "0.1.0"\n#define F(n) ((n) + 1)\n  #  define G 7   /* spaced */\n')
    assert gen_limits.read_defines(text) == [("A", 12, ""), ("B", 0x68, "hex"), ("C", 343000, "suffix"),
                                             ("D", -20, ""), ("E", "0.1.0", ""), ("G", 7, "spaced")]


def test_the_repository_stands_alone():
    # Nothing tracked may point into the background folder beside the clone or on this machine: a reader of the
    # code has neither; what a link needs is written into docs/. (The pattern is built from parts, so that this
    # file does not match it either.)
    shared = "/" + "shared"
    found = subprocess.run(["git", "grep", "-n", "-I", "-E", r"\.\." + shared + "|/work" + shared], cwd=ROOT,
                           capture_output=True, text=True)
    if found.returncode not in (0, 1):
        pytest.skip(f"not a git checkout: {found.stderr.strip()}")
    assert found.returncode == 1 and not found.stdout, found.stdout


def test_sdk_error_table_matches_csv():
    import csv

    from isas_crawler._errors import ERRORS
    with open(ROOT / "docs" / "errors.csv", newline="") as f:
        rows = {int(r["code"]): (r["name"], int(r["http"])) for r in csv.DictReader(f)}
    assert {code: (name, http) for code, (name, http, _kind, _desc) in ERRORS.items()} == rows
    assert all(400 <= http < 500 for _name, http in rows.values())


def test_bootstrap_second_run_changes_nothing():
    # make test has just run the bootstrap, so this run must find everything in place and install nothing.
    result = subprocess.run([str(ROOT / "tools" / "bootstrap")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "ready" in result.stdout
    for word in ("installing", "assembling", "creating", "removing"):
        assert word not in result.stdout + result.stderr


UNPRIVILEGED = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "--"]


def test_bootstrap_without_root_prints_the_install_line_and_stops():
    # The Debian check comes first and needs nothing but the script, so a copy in a folder that uid 65534 may
    # enter runs it: the clone itself may lie in a private folder (mktemp -d, a 0700 home) that user cannot enter.
    env = dict(os.environ, ISAS_DEBS="make isas-no-such-package")
    with tempfile.TemporaryDirectory(dir="/tmp" if os.path.isdir("/tmp") else None) as tmp:
        script = Path(tmp) / "tools" / "bootstrap"
        script.parent.mkdir()
        shutil.copy2(ROOT / "tools" / "bootstrap", script)
        prefix = []
        if os.geteuid() == 0:
            for folder in (Path(tmp), script.parent):
                folder.chmod(0o755)
            prefix = UNPRIVILEGED
            if subprocess.run(prefix + ["test", "-x", str(script)]).returncode != 0:
                pytest.skip(f"uid 65534 cannot reach {script} (a private temporary folder): the non-root path is "
                            "not checked here")
        result = subprocess.run(prefix + [str(script)], capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "apt-get install -y isas-no-such-package" in result.stderr
    assert "run this as root" in result.stderr
    assert "ready" not in result.stdout
