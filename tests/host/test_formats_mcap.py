"""run.mcap (formats.mcaplog): what a run directory holds for Foxglove, read back with the mcap package's reader,
and `crawler log convert` making the same file of the run's JSON-lines log."""
import base64
import json

import numpy as np
import pytest
from mcap.reader import make_reader

from isas_crawler.runs.headless import log_to_mcap, replay, simulate
from isas_crawler.cli import main as crawler_main
from isas_crawler.formats import mcaplog, rosmap
from isas_crawler.runlog import read_runlog
from isas_crawler.sim import default_scene_path, load_scene

STEPS = 12


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    ctl, metrics = simulate(load_scene(default_scene_path()), STEPS, particles=40, seed=3, out=out)
    return out, ctl, metrics


def _raw(path):
    """(schema name, schema encoding, message encoding, log time, data) of every message, in file order."""
    with open(path, "rb") as f:
        return [(s.name, s.encoding, c.message_encoding, c.topic, m.log_time, json.loads(m.data))
                for s, c, m in make_reader(f).iter_messages()]


def test_every_run_directory_holds_run_mcap_and_a_ros_map(run):
    out, ctl, metrics = run
    for name in ("run.jsonl", "run.mcap", "map.yaml", "map.pgm", "map.png", "metrics.json"):
        assert (out / name).is_file(), name
    assert metrics["files"]["mcap"] == str(out / "run.mcap")
    # map.yaml is the best particle's map, cell for cell
    m = rosmap.read_map(out / "map.yaml")
    assert m.grid == ctl.slam.grid and np.array_equal(m.ml_map(), ctl.slam.best_map())


def test_mcap_topics_counts_and_times(run):
    out, ctl, _ = run
    records = read_runlog(out / "run.jsonl")
    msgs = _raw(out / "run.mcap")
    by_topic = {}
    for schema, schema_enc, msg_enc, topic, t, data in msgs:
        assert (schema_enc, msg_enc) == ("jsonschema", "json")
        assert schema == mcaplog.TOPICS[topic]
        by_topic.setdefault(topic, []).append((t, data))
    assert set(by_topic) == set(mcaplog.TOPICS)
    # one message per SLAM step on the filter's topics (step 0: the initial scan), one per record on the others
    for topic in mcaplog.STEP_TOPICS + ("/sonar",):
        assert len(by_topic[topic]) == STEPS + 1, topic
    for topic, kind in (("/command", "command"), ("/reply", "reply"), ("/motion", "motion")):
        assert len(by_topic[topic]) == sum(r["type"] == kind for r in records) >= STEPS, topic
    for topic, items in by_topic.items():
        times = [t for t, _ in items]
        assert all(a < b for a, b in zip(times, times[1:])), topic  # increasing, in the run's time
        first = records[0]["t"] * 1e9
        assert first - 1e6 <= times[0] and times[-1] <= records[-1]["t"] * 1e9 + 1e6
        for t, data in items:  # the message's own stamp is its log time
            assert data["timestamp"]["sec"] * 10**9 + data["timestamp"]["nsec"] == t
    # the content is the run's: the routes, the last map, the particles, the protocol exchange
    est = np.array([[d["pose"]["position"]["x"], d["pose"]["position"]["y"], mcaplog.yaw_of(d["pose"])]
                    for _, d in by_topic["/pose/estimate"]])
    assert np.allclose(est, np.array(ctl.est_route), atol=1e-12)
    true = np.array([[d["pose"]["position"]["x"], d["pose"]["position"]["y"]] for _, d in by_topic["/pose/true"]])
    assert np.allclose(true, np.array(ctl.true_route)[:, :2])
    assert len(by_topic["/route/true"][-1][1]["poses"]) == STEPS + 1
    grid = by_topic["/map"][-1][1]
    cells = mcaplog.grid_cells(grid)
    assert grid["frame_id"] == "map" and grid["column_count"] == ctl.slam.grid.width
    assert np.array_equal(cells["log_odds"], ctl.slam.best_log_odds())
    ml = ctl.slam.best_map()
    assert set(np.unique(cells["red"][ml == 1])) == {0} and set(np.unique(cells["red"][ml == -1])) == {205}
    assert len(by_topic["/map"][0][1]["data"]) < len(grid["data"]) * 2  # the map grows, the grid stays
    pts = np.frombuffer(base64.b64decode(by_topic["/particles"][-1][1]["data"]), "<f4").reshape(-1, 5)
    assert np.allclose(pts[:, :2], ctl.slam.poses[:, :2], atol=1e-5) and pts[:, 4].sum() == pytest.approx(1, 1e-5)
    commands = [d["line"] for _, d in by_topic["/command"]]
    assert commands == [r["line"] for r in records if r["type"] == "command"]
    assert all(d["reply"] is not None or d["error"] is not None for _, d in by_topic["/reply"])
    sonar = by_topic["/sonar"][1][1]
    assert len(sonar["beams"]) == 4 and sonar["frame_id"] == "base_link"
    b = sonar["beams"][0]
    assert b["mount"]["x"] > 0 and b["cone"] > 0 and len(b["readings"]) == 10


def test_the_json_lines_converter_makes_the_same_file(run, tmp_path):
    out, _, _ = run
    done = log_to_mcap(out / "run.jsonl", tmp_path / "converted.mcap")
    # the filter's settings come from the log's start record; the replay reproduces the run exactly
    assert done["settings"]["particles"] == 40 and done["settings"]["seed"] == 3
    assert done["estimate_strayed_m"] == 0.0 and done["steps"] == STEPS
    assert _raw(tmp_path / "converted.mcap") == _raw(out / "run.mcap")


def test_replay_and_the_cli(run, tmp_path, capsys):
    out, _, _ = run
    ctl, m = replay(out / "run.jsonl", particles=25, seed=1, out=tmp_path / "replay")
    for name in ("run.mcap", "map.yaml", "map.pgm"):
        assert (tmp_path / "replay" / name).is_file()
    got = mcaplog.read_mcap(tmp_path / "replay" / "run.mcap", topics=["/pose/estimate", "/command"])
    assert len(got["/pose/estimate"]) == STEPS + 1  # the replay's own estimates, stamped in the run's time
    assert got["/command"] == mcaplog.read_mcap(out / "run.mcap", topics=["/command"])["/command"]

    assert crawler_main(["log", "info", str(out / "run.mcap")]) == 0
    text = capsys.readouterr().out
    assert "/map" in text and "foxglove.Grid" in text and f"{STEPS + 1:>6}" in text
    assert crawler_main(["log", "convert", str(out / "run.jsonl"), str(tmp_path / "c.mcap"), "--particles", "10"]) \
        == 0
    assert "differs from the logged one" in capsys.readouterr().err  # another filter than the run's: said so
    gyro_run = tmp_path / "gyro_run"  # a run with the gyro converts with it by default, without it on --no-gyro
    simulate(load_scene(default_scene_path()), 3, particles=10, seed=3, out=gyro_run, gyro=True)
    for flags, with_gyro in (([], True), (["--no-gyro"], False)):
        assert crawler_main(["log", "convert", str(gyro_run / "run.jsonl"), str(tmp_path / "g.mcap"), *flags]) == 0
        assert (", gyro" in capsys.readouterr().out) is with_gyro
    assert crawler_main(["log", "show", str(out / "run.mcap"), "--out", str(tmp_path / "show.png"), "--step", "4"]) \
        == 0
    assert (tmp_path / "show.png").stat().st_size > 10_000
    assert crawler_main(["log", "convert", str(tmp_path / "none.jsonl"), str(tmp_path / "x.mcap")]) == 2
    (tmp_path / "bad.mcap").write_bytes(b"not an mcap file")
    assert crawler_main(["log", "info", str(tmp_path / "bad.mcap")]) == 2
    assert "bad.mcap" in capsys.readouterr().err


def test_map_convert_both_ways(run, tmp_path, capsys):
    out, _, _ = run
    scene_file = tmp_path / "from-map.json"
    assert crawler_main(["map", "convert", str(out / "map.yaml"), str(scene_file), "--start", "0.5,0.3,0"]) == 0
    made = load_scene(scene_file)
    assert made.name == "from-map" and made.start == (0.5, 0.3, 0.0) and len(made.walls) > 10
    assert crawler_main(["map", "convert", str(scene_file), str(tmp_path / "again.yaml"), "--resolution", "0.05"]) \
        == 0
    again = rosmap.read_map(tmp_path / "again.yaml")
    assert again.resolution == 0.05 and (again.occupancy == 100).any()
    assert crawler_main(["map", "convert", str(out / "map.yaml"), str(tmp_path / "x.yaml")]) == 2
    assert crawler_main(["map", "convert", str(out / "map.yaml"), str(tmp_path / "x.png")]) == 2
    assert crawler_main(["map", "convert", str(out / "map.yaml"), str(tmp_path / "x.json"), "--start", "1,2"]) == 2
    assert "X,Y,THETA" in capsys.readouterr().err
