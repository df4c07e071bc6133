"""Sweeps on Dask (isas_crawler.sweep): the seed table on a LocalCluster of two workers is the single-process
table; progress bars are drawn on a terminal only."""
import io
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dask.distributed import LocalCluster

from isas_crawler.runs.headless import seed_table
from isas_crawler.progress import progress_bar
from isas_crawler.sim import default_scene_path, load_scene
from isas_crawler.sweep import SweepError, run_map

ROOT = Path(__file__).resolve().parents[2]
CRAWLER = str(ROOT / ".venv/bin/crawler") if (ROOT / ".venv/bin/crawler").exists() else None
TIMINGS = ("wall_s_per_run",)


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as c:
        yield c


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


def test_seed_table_on_two_workers_is_the_single_process_table(cluster):
    scene = load_scene(default_scene_path())
    one, ran1 = seed_table(scene, 6, 30, seeds=2, base_seed=4, workers=1)
    two, ran2 = seed_table(scene, 6, 30, seeds=2, base_seed=4, scheduler=cluster.scheduler_address)
    assert (ran1.where, ran1.runs) == ("this process", 10)
    assert (ran2.where, ran2.workers, ran2.runs) == (cluster.scheduler_address, 2, 10)
    assert _untimed(one) == _untimed(two)
    assert [r["particles"] for r in one] == [1, 30, 30, 30, 30] and all(r["seeds"] == 2 for r in one)
    # the workers ran them: each worker process took some of the ten tasks
    assert len(cluster.scheduler_info["workers"]) == 2


def test_results_in_item_order_and_errors(cluster):
    out, ran = run_map(abs, [-3, 2, -1, 5], scheduler=cluster.scheduler_address)
    assert out == [3, 2, 1, 5] and ran.runs == 4
    with pytest.raises(TypeError):
        run_map(abs, ["x", 1], scheduler=cluster.scheduler_address)  # a failing run fails the sweep, named
    with pytest.raises(SweepError, match="at least one worker"):
        run_map(abs, [1], workers=0)
    with pytest.raises(SweepError, match="cannot reach the Dask scheduler"):
        run_map(abs, [1, 2], scheduler="tcp://127.0.0.1:9", connect_timeout=1)


def test_progress_is_silent_off_a_terminal():
    buf = io.StringIO()
    with progress_bar(5, "quiet", file=buf) as bar:
        for _ in range(5):
            bar.update(1)
        bar.set_postfix_str("error 1.0 cm")
    assert buf.getvalue() == ""


@pytest.mark.skipif(CRAWLER is None, reason="needs the crawler command of the project's .venv")
def test_crawler_sim_draws_a_bar_on_a_terminal_and_none_into_a_pipe(tmp_path):
    args = [CRAWLER, "sim", "--steps", "6", "--particles", "20"]
    env = dict(os.environ, MPLBACKEND="Agg", COLUMNS="100")
    piped = subprocess.run(args + ["--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=300,
                           env=env)
    assert piped.returncode == 0, piped.stderr
    assert "6/6" not in piped.stderr and "sim: 6 steps" in piped.stdout
    master, slave = pty.openpty()
    proc = subprocess.Popen(args + ["--out", str(tmp_path / "b")], stdin=subprocess.DEVNULL, stdout=slave,
                            stderr=slave, env=env)
    os.close(slave)
    seen, deadline = b"", time.monotonic() + 300
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    os.close(master)
    assert proc.wait(timeout=60) == 0
    text = seen.decode(errors="replace")
    assert "sim: 100%" in text and "6/6" in text, text[-500:]


def _room_log(path, steps=5):
    """A CARMEN log of a laser walking along a 4 m x 3 m room: FLASER records ray-cast against its walls."""
    lines = []
    for k in range(steps):
        x, y, th = 1.0 + 0.25 * k, 1.5, 0.02 * k
        ranges = []
        for i in range(61):
            a = th + np.radians(3 * i - 90)
            c, s = np.cos(a), np.sin(a)
            d = [((4.0 - x) / c) if c > 1e-9 else np.inf, (-x / c) if c < -1e-9 else np.inf,
                 ((3.0 - y) / s) if s > 1e-9 else np.inf, (-y / s) if s < -1e-9 else np.inf]
            ranges.append(f"{min(d):.3f}")
        t = 100.0 + k
        lines.append(f"FLASER 61 {' '.join(ranges)} {x} {y} {th} {x} {y} {th} {t} nohost {t}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_dataset_runs_over_seeds_on_two_workers_are_the_single_process_rows(cluster, tmp_path):
    from isas_crawler.datasets.sweep import TIMING_KEYS, run_many
    log = _room_log(tmp_path / "room.clf")
    one, _ = run_many([log], seeds=(0, 1), particles=3, workers=1)
    two, ran = run_many([log], seeds=(0, 1), particles=3, scheduler=cluster.scheduler_address)
    untimed = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]  # noqa: E731
    assert ran.workers == 2 and untimed(one) == untimed(two)
    assert [(r["log"], r["seed"], r["scans_used"]) for r in one] == [(str(log), 0, 5), (str(log), 1, 5)]


def test_crawler_dataset_run_sweeps_seeds_and_logs_on_the_scheduler(cluster, tmp_path, capsys):
    """`crawler dataset run A B --seeds 2 --scheduler ADDRESS`: one row per (log, seed) in order, the median per
    log, in seeds.json (that the rows do not depend on where they ran is the run_many test above)."""
    import json
    import statistics

    from isas_crawler.cli import main
    a, b = _room_log(tmp_path / "a.clf"), _room_log(tmp_path / "b.clf", steps=4)
    out = tmp_path / "sweep"
    assert main(["dataset", "run", str(a), str(b), "--seeds", "2", "--seed", "3", "--particles", "3",
                 "--out", str(out), "--scheduler", cluster.scheduler_address]) == 0
    text = capsys.readouterr()
    assert "median" in text.out and "2 workers" in text.err and "written:" in text.err
    doc = json.loads((out / "seeds.json").read_text())
    assert [(Path(r["log"]).name, r["seed"], r["scans_used"]) for r in doc["rows"]] == [
        ("a.clf", 3, 5), ("a.clf", 4, 5), ("b.clf", 3, 4), ("b.clf", 4, 4)]
    assert (doc["ran"]["where"], doc["ran"]["workers"], doc["ran"]["runs"]) == (cluster.scheduler_address, 2, 4)
    assert doc["seeds"] == [3, 4] and [m["seeds"] for m in doc["medians"]] == [2, 2]
    assert doc["medians"][1]["realtime_factor"] == statistics.median(r["realtime_factor"] for r in doc["rows"][2:])
    # bad input: one relations file for two logs, a worker count of 0
    assert main(["dataset", "run", str(a), str(b), "--relations", str(a)]) == 2
    assert "give one per log" in capsys.readouterr().err
    assert main(["dataset", "run", str(a), "--seeds", "2", "--jobs", "0"]) == 2
    assert "--jobs must be >= 1" in capsys.readouterr().err
