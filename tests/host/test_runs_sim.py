"""`crawler sim` and `crawler replay` as a user runs them, the automatic route, and the controller's run log."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from isas_crawler.control import Controller
from isas_crawler.plots import EST_COLOUR, TRUE_COLOUR, WALL_COLOUR
from isas_crawler.control.route import Pilot, RouteError, auto_route, clearance, nominal_path, wall_segments
from isas_crawler.runs.headless import make_slam
from isas_crawler.errors import CrawlerError
from isas_crawler.robot import Crawler
from isas_crawler.runlog import RunLog, read_runlog, steps as runlog_steps
from isas_crawler.sim import SimCrawler, load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parents[2]
CRAWLER = [sys.executable, "-m", "isas_crawler.cli"] if not (ROOT / ".venv/bin/crawler").exists() else \
    [str(ROOT / ".venv/bin/crawler")]
SCENES = ("table", "corridor", "room")


def crawler(*args, cwd=None, timeout=120):
    return subprocess.run(CRAWLER + [str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd or ROOT, env=dict(os.environ, MPLBACKEND="Agg"))


def colour_pixels(png, colour, tol=0.06):
    img = imread(png)[..., :3]
    rgb = np.array([int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    return int(np.all(np.abs(img - rgb) < tol, axis=-1).sum())


def check_metrics(m, particles, steps):
    assert m["particles"] == particles and m["steps"] == steps and m["seed"] == 0
    assert 0 <= m["final_error_m"] <= m["max_error_m"] and 0 <= m["mean_error_m"] <= m["max_error_m"]
    assert m["max_error_m"] < 0.3  # a 100-particle filter stays within the arena on a short route
    assert 0.5 < m["map_quality"] <= 1.0


def test_sim_writes_pictures_metrics_and_log(tmp_path):
    r = crawler("sim", "--steps", 40, "--particles", 100, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    assert "40 steps, 100 particles" in r.stdout and "40/40" not in r.stderr  # summary; no bar into a pipe
    m = json.loads((tmp_path / "metrics.json").read_text())
    check_metrics(m, 100, 40)
    for name in ("map.png", "routes.png", "error.png"):
        assert imread(tmp_path / name).shape[0] > 300
    # the published map in map_server's format beside the best particle's, and its figures in the metrics
    assert (tmp_path / "published_map.yaml").is_file() and (tmp_path / "published_map.pgm").is_file()
    assert 0.5 < m["published_map_strict_accuracy"] <= 1.0 and m["published_map_cells_known"] > 0
    # the map shows the walls (orange), both routes (red, blue) and mapped obstacles (black)
    for colour in (WALL_COLOUR, TRUE_COLOUR, EST_COLOUR, "#000000"):
        assert colour_pixels(tmp_path / "map.png", colour) > 50, colour
    assert colour_pixels(tmp_path / "error.png", "#2ca02c") > 50
    recs = read_runlog(tmp_path / "run.jsonl")
    steps = runlog_steps(recs)
    assert len(steps) == 41 and all(s["true_pose"] is not None for s in steps)
    assert sum(r["type"] == "pose" and r["kind"] == "estimated" for r in recs) == 41
    route = json.loads((tmp_path / "route.json").read_text())["motions"]
    assert route == [s["motion"] for s in steps[1:]]


def test_replay_of_a_sim_log_reproduces_the_run(tmp_path):
    sim_out, rep_out = tmp_path / "sim", tmp_path / "replay"
    assert crawler("sim", "--steps", 30, "--particles", 100, "--out", sim_out).returncode == 0
    r = crawler("replay", sim_out / "run.jsonl", "--particles", 100, "--out", rep_out)
    assert r.returncode == 0, r.stderr
    a = json.loads((sim_out / "metrics.json").read_text())
    b = json.loads((rep_out / "metrics.json").read_text())
    # same motions, same scans, same filter seed: the same estimate, step for step
    for k in ("steps", "final_error_m", "max_error_m", "mean_error_m", "map_quality"):
        assert a[k] == pytest.approx(b[k]), k
    assert colour_pixels(rep_out / "map.png", TRUE_COLOUR) > 50


def test_sim_on_the_default_route_file(tmp_path):
    r = crawler("sim", "--particles", 50, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    n = len(json.loads((ROOT / "scenes" / "table.route.json").read_text())["motions"])
    assert json.loads((tmp_path / "metrics.json").read_text())["steps"] == n
    assert "table.route.json" in r.stderr


def test_sim_seeds_prints_the_median_table(tmp_path):
    r = crawler("sim", "--steps", 12, "--particles", 20, "--seeds", 2, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert lines[0].startswith("median over 2 seeds, 12 steps") and len(lines) == 2 + 5
    rows = json.loads((tmp_path / "seeds.json").read_text())["rows"]
    assert [(x["particles"], x["likelihood"], x["unknown_heading_deg"]) for x in rows] == [
        (1, "-", None), (20, "sonar", None), (20, "heuristic", None), (20, "sonar", 10.0), (20, "heuristic", 10.0)]
    assert all(0 <= x["final_error_m"] < 0.5 for x in rows)


@pytest.mark.parametrize("args, message", [
    (["--scene", "no/such/scene.json"], "cannot read"),
    (["--route", "no/such/route.json"], "cannot read"),
    (["--steps", "0"], "--steps must be >= 1"),
    (["--particles", "0"], "--particles must be >= 1"),
])
def test_sim_bad_input_is_a_clear_error(tmp_path, args, message, capsys):
    from isas_crawler.cli import main
    assert main(["sim", *args, "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_replay_bad_input_is_a_clear_error(tmp_path, capsys):
    from isas_crawler.cli import main
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"t": 1, "type": "scan", "ranges": [1, 1, 1, 1]}\nnot json\n')
    assert main(["replay", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "bad.jsonl:2: not JSON" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.jsonl")]) == 2
    assert "no run log" in capsys.readouterr().err
    empty = tmp_path / "empty.jsonl"
    empty.write_text('{"t": 1, "type": "note", "text": "nothing"}\n')
    assert main(["replay", str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "no scans" in capsys.readouterr().err


@pytest.mark.parametrize("name", SCENES)
def test_automatic_route_keeps_clear_of_walls_and_revisits(name):
    scene = load_scene(ROOT / "scenes" / f"{name}.json")
    segs = wall_segments(scene.walls)
    # nominal (noise-free) planning
    route = auto_route(scene, 150)
    path = nominal_path(scene.start, route)
    assert clearance(path[:, :2], segs).min() > 0.1
    # steered by the true pose of a noisy simulated crawler
    sim, pilot = SimCrawler(scene, seed=3), Pilot(scene, steps=150)
    for _ in range(150):
        getattr(sim, pilot.next(sim.true_pose))()
    true = sim.true_path
    assert clearance(true[:, :2], segs).min() > 0.08
    span = np.ptp(true[:, :2], axis=0)
    assert span.max() > 0.3  # it goes places
    # revisits: some place is passed again after at least 30 steps away
    d = np.hypot(*(true[:, None, :2] - true[None, :, :2]).transpose(2, 0, 1))
    far_apart_in_time = np.abs(np.arange(len(true))[:, None] - np.arange(len(true))[None, :]) > 30
    assert (d[far_apart_in_time] < 0.05).any()


def test_a_scene_with_no_room_at_the_start_is_refused():
    scene = scene_from_dict({"walls": [[[0, 0], [0.1, 0], [0.1, 0.1], [0, 0.1], [0, 0]]], "start": [0.05, 0.05, 0]})
    with pytest.raises(RouteError, match="no room to move"):
        auto_route(scene, 10)


def test_controller_logs_steps_for_replay_and_rejects_unknown_motions(tmp_path):
    scene = load_scene(ROOT / "scenes" / "table.json")
    log = RunLog(tmp_path / "run.jsonl")
    sim = SimCrawler(scene, seed=1, log=log)
    slam = make_slam(30, None, scene.start, scene.walls, seed=1)
    ctl = Controller(sim, slam, truth=lambda: sim.true_pose, walls=scene.walls)
    with pytest.raises(ValueError, match="unknown motion"):
        ctl.enqueue("forward", "jump")
    assert ctl.queue == []
    ctl.enqueue("forward", "turn_left", "step_right")
    assert ctl.execute() == 3 and ctl.queue == []
    log.close()
    steps = runlog_steps(read_runlog(tmp_path / "run.jsonl"))
    assert [s["motion"] for s in steps] == [None, "forward", "turn_left", "step_right"]
    np.testing.assert_allclose([s["true_pose"] for s in steps], sim.true_path)
    np.testing.assert_allclose(np.array(ctl.true_route), sim.true_path)
    assert ctl.metrics()["steps"] == 3


def test_controller_over_an_unreachable_robot_fails_clearly():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    robot = Crawler.connect(f"http://127.0.0.1:{port}", timeout=1.0)
    ctl = Controller(robot, make_slam(10, None), truth=None)
    ctl.enqueue("forward")
    with pytest.raises(CrawlerError):
        ctl.execute()
    assert ctl.queue == ["forward"] and ctl.steps == 0  # the initial scan failed: nothing moved, nothing lost
    robot.close()


@pytest.mark.parametrize("heading_deg,gyro,calibrate", [(None, False, False), (10.0, False, False),
                                                       (None, True, False), (None, True, True)])
def test_sim_through_the_controller_matches_the_slam_experiment(heading_deg, gyro, calibrate):
    """The controller's path (crawler API, run log) and slam.experiment's direct loop see the same world and the
    same filter: the figures of `crawler sim` and of the SLAM's accuracy table agree run for run, with the gyro
    (the IMU's turn after each MOVE, GyroZero's turn_sigma) too, and with the gyro calibrated first."""
    import math

    from isas_crawler.runs.headless import simulate
    from isas_crawler.sim import load_route
    from isas_crawler.slam.experiment import run_experiment
    scene = load_scene(ROOT / "scenes" / "table.json")
    route = load_route(ROOT / "scenes" / "table.route.json")[:25]
    ctl, m = simulate(scene, route, 50, 4, unknown_heading_deg=heading_deg, gyro=gyro, calibrate_gyro=calibrate)
    r = run_experiment(scene, route, 50, 4, unknown_heading=math.radians(heading_deg) if heading_deg else None,
                       gyro=gyro, calibrate_gyro=calibrate)
    assert m["gyro"] == r.metrics["gyro"] == gyro
    assert m["gyro_scale_calibrated"] == r.metrics["gyro_scale_calibrated"]
    assert (m["gyro_scale_calibrated"] is not None) == calibrate
    np.testing.assert_allclose(np.array(ctl.true_route), r.true_poses)
    np.testing.assert_allclose(np.array(ctl.est_route), r.est_poses)
    assert m["final_error_m"] == pytest.approx(r.metrics["final_error_m"])
    assert m["map_quality"] == pytest.approx(r.metrics["map_accuracy"])
    # and the published map (slam.publish, rebuilt from the best path and every reading) is the experiment's too
    np.testing.assert_array_equal(ctl.published_map(), r.published_map)
    assert m["published_map_strict_accuracy"] == pytest.approx(r.metrics["published_map_strict_accuracy"])


def test_gui_refuses_clearly_without_a_display_or_with_bad_options(tmp_path, monkeypatch, capsys):
    from isas_crawler.cli import main
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["sim", "--steps", "2", "--particles", "20", "--no-gyro", "--out", "nogyro"]) == 0
    for args, message in (([], "no display"), (["--target", "bogus"], "--target must be"),
                          (["--replay", "nogyro/run.jsonl", "--gyro"], "no IMU replies"),
                          (["--script", "jump"], "unknown"), (["--replay", "none.jsonl"], "no run log"),
                          (["--target", "twin", "--firmware", "none.elf"], "make build")):
        assert main(["gui", *args]) == 2, args
        assert message in capsys.readouterr().err, args


def test_sim_with_the_gyro_from_the_command_line_and_a_firmware_without_it(tmp_path, capsys):
    from isas_crawler.cli import main
    from isas_crawler.motion_model import GYRO_REST_READS
    from isas_crawler.readings import ImuReading

    assert main(["sim", "--steps", "6", "--particles", "20", "--gyro", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["gyro"] is True and m["steps"] == 6
    imu_commands = [r for r in read_runlog(tmp_path / "run.jsonl") if r["type"] == "command" and r["line"] == "IMU"]
    # at every rest (the start and after each scan) GYRO_REST_READS reads for the zero rate, then the MOVE's turn
    assert len(imu_commands) == 7 * GYRO_REST_READS + 6

    class OldFirmware(SimCrawler):  # an IMU reply from before the firmware summed the z rate
        def imu(self):
            r = super().imu().raw
            return ImuReading.from_reply({k: v for k, v in r.items() if k != "yaw_cdeg"})

    scene = load_scene(ROOT / "scenes" / "table.json")
    log = RunLog(tmp_path / "old.jsonl")
    robot = OldFirmware(scene, seed=1, log=log)
    ctl = Controller(robot, make_slam(10, start=scene.start, walls=scene.walls, seed=1), truth=lambda: robot.true_pose,
                     walls=scene.walls, gyro=True)
    ctl.enqueue("forward", "turn_left")
    assert ctl.execute() == 2
    log.close()
    notes = [r["text"] for r in read_runlog(tmp_path / "old.jsonl") if r["type"] == "note"]
    assert sum("no gyro turn" in t for t in notes) == 2


def test_replay_with_the_gyro_reproduces_a_gyro_run_and_refuses_a_log_without_it(tmp_path, capsys):
    from isas_crawler.cli import main

    gyro_out, plain_out = tmp_path / "gyro", tmp_path / "plain"
    # crawler sim uses the gyro by default, as crawler demo does (runs.headless.DEFAULT_GYRO)
    assert main(["sim", "--steps", "20", "--particles", "60", "--out", str(gyro_out)]) == 0
    assert "gyro" in capsys.readouterr().err
    a = json.loads((gyro_out / "metrics.json").read_text())
    assert a["gyro"] is True
    # replay takes the gyro as the logged run did, unless told otherwise
    for args, out in ((["--gyro"], "r1"), ([], "r0")):
        assert main(["replay", str(gyro_out / "run.jsonl"), "--particles", "60", *args,
                     "--out", str(tmp_path / out)]) == 0
        b = json.loads((tmp_path / out / "metrics.json").read_text())
        for k in ("steps", "final_error_m", "max_error_m", "mean_error_m", "map_quality"):
            assert a[k] == pytest.approx(b[k]), (out, k)
        assert b["gyro"] is True
    assert main(["replay", str(gyro_out / "run.jsonl"), "--particles", "60", "--no-gyro",
                 "--out", str(tmp_path / "r3")]) == 0
    assert json.loads((tmp_path / "r3" / "metrics.json").read_text())["gyro"] is False
    assert main(["sim", "--steps", "5", "--particles", "20", "--no-gyro", "--out", str(plain_out)]) == 0
    assert ", no gyro" in capsys.readouterr().err
    assert json.loads((plain_out / "metrics.json").read_text())["gyro"] is False
    assert main(["replay", str(plain_out / "run.jsonl"), "--out", str(tmp_path / "r4")]) == 0
    assert json.loads((tmp_path / "r4" / "metrics.json").read_text())["gyro"] is False
    assert main(["replay", str(plain_out / "run.jsonl"), "--gyro", "--out", str(tmp_path / "r2")]) == 2
    assert "recorded without --gyro" in capsys.readouterr().err


def test_a_calibrated_gyro_run_replays_through_the_same_scale(tmp_path):
    """`crawler sim --calibrate-gyro` logs the fitted scale in its start record, so `crawler replay` reads the
    turns through it and reproduces the run's estimate."""
    from isas_crawler.cli import main
    from isas_crawler.runs.headless import log_settings
    run, again = tmp_path / "run", tmp_path / "replay"
    assert main(["sim", "--steps", "6", "--particles", "30", "--seed", "13", "--calibrate-gyro",
                 "--out", str(run)]) == 0
    m = json.loads((run / "metrics.json").read_text())
    logged = log_settings(read_runlog(run / "run.jsonl"))["gyro_calibration"]
    assert logged["scale"] == m["gyro_scale_calibrated"] < -0.02  # seed 13's part reads 2.6 % short
    assert main(["replay", str(run / "run.jsonl"), "--particles", "30", "--seed", "13", "--out", str(again)]) == 0
    r = json.loads((again / "metrics.json").read_text())
    assert r["final_error_m"] == pytest.approx(m["final_error_m"]) and r["max_error_m"] == pytest.approx(m["max_error_m"])
