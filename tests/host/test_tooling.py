"""The project's own tooling: the bootstrap's no-op and non-root paths, the generated error tables."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_error_tables_are_generated_from_errors_csv():
    # The firmware header and the SDK module must be exactly what tools/gen_errors.py makes of docs/errors.csv.
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_errors.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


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


def _as_unprivileged():
    if os.geteuid() != 0:
        return []
    return ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "--"]


def test_bootstrap_without_root_prints_the_install_line_and_stops():
    env = dict(os.environ, ISAS_DEBS="make isas-no-such-package")
    result = subprocess.run(_as_unprivileged() + [str(ROOT / "tools" / "bootstrap")],
                            capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 2
    assert "apt-get install -y isas-no-such-package" in result.stderr
    assert "run this as root" in result.stderr
    assert "ready" not in result.stdout
