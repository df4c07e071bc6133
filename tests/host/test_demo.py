"""`crawler demo` and `crawler gui --target twin` through the real firmware: they need the ELF (`make build`) and the
hil rig (`make rig`), which `make test` builds before the suites; without them the demo's clear error is tested."""
import json
import subprocess
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.figure import Figure

from isas_crawler.gui.logic import GuiLogic
from isas_crawler.control.targets import DEFAULT_ELF, DEFAULT_RIG
from isas_crawler.runlog import read_runlog, steps as runlog_steps
from isas_crawler.sim import default_scene_path, load_scene

ROOT = Path(__file__).resolve().parents[2]
CRAWLER = str(ROOT / ".venv" / "bin" / "crawler")


def need_twin_parts():
    assert DEFAULT_ELF.is_file(), f"{DEFAULT_ELF} missing: run `make build` (make test does)"
    assert DEFAULT_RIG.is_file(), f"{DEFAULT_RIG} missing: run `make rig` (make test does)"


def test_demo_short_run_through_the_twin(tmp_path):
    need_twin_parts()
    out = tmp_path / "demo"
    r = subprocess.run([CRAWLER, "demo", "--steps", "3", "--particles", "200", "--no-gyro", "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    # it says what it does, then the summary
    for text in ("demo: starting the digital twin", "demo: twin up in", "demo: walking 3 motions over REST",
                 "demo done: 3 steps", "pictures:"):
        assert text in r.stdout, text
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 3 and m["particles"] == 200 and m["target"] == "twin" and m["failure"] is None
    assert m["gyro"] is False and 0 <= m["map_strict_accuracy"] <= m["map_accuracy"]
    assert 0 <= m["final_error_m"] <= m["max_error_m"] < 0.05
    for f in ("map.png", "routes.png", "error.png", "run.jsonl"):
        assert (out / f).stat().st_size > 1000, f
    recs = read_runlog(out / "run.jsonl")
    steps = runlog_steps(recs)
    route = json.loads((ROOT / "scenes" / "table.route.json").read_text())["motions"][:3]
    assert [s["motion"] for s in steps] == [None] + route
    # the true route comes from the twin's world, moved by the servo pulses the firmware produced
    true = np.array([s["true_pose"] for s in steps])
    start = np.array(load_scene(default_scene_path()).start)
    np.testing.assert_allclose(true[0], start, atol=0.01)  # the start-up pulses may nudge it a little
    assert np.all(np.abs(true[1:] - true[:-1]).sum(axis=1) > 0.005)  # every MOVE moved the crawler
    # the commands went over REST to the firmware and came back as its replies
    assert any(r["type"] == "command" and r["line"].startswith("MOVE") for r in recs)
    assert sum(r["type"] == "scan" for r in recs) == 4
    assert not any(r["type"] == "command" and r["line"].startswith("IMU") for r in recs)  # --no-gyro
    # and the same run for ROS and Foxglove: the map, and the run through the firmware as MCAP
    from isas_crawler.formats import mcaplog, rosmap
    assert (rosmap.read_map(out / "map.yaml").occupancy == 100).any()
    held = mcaplog.summary(out / "run.mcap")["topics"]
    assert held["/map"] == ("foxglove.Grid", 4) and held["/pose/true"] == ("foxglove.PoseInFrame", 4)
    assert held["/command"][1] == sum(r["type"] == "command" for r in recs)


def test_demo_with_the_gyro_reads_the_firmware_sum_of_the_twin_turns(tmp_path):
    """The gyro (the demo's default): after each MOVE's scan the controller reads IMU; its yaw is the firmware's
    sum of the twin's gyro, the true turn through the part's errors (physics.Gyro: offset over the gait, scale,
    noise)."""
    need_twin_parts()
    route = tmp_path / "turns.route.json"
    route.write_text(json.dumps({"name": "turns", "motions": ["turn_left", "forward", "turn_right"]}))
    out = tmp_path / "demo"
    r = subprocess.run([CRAWLER, "demo", "--route", str(route), "--particles", "100", "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "with the gyro" in r.stdout and "the IMU's turn" in r.stdout
    assert json.loads((out / "metrics.json").read_text())["gyro"] is True
    steps = runlog_steps(read_runlog(out / "run.jsonl"))
    assert [s["motion"] for s in steps] == [None, "turn_left", "forward", "turn_right"]
    true = np.array([s["true_pose"] for s in steps])
    for k in (1, 2, 3):
        turn = np.degrees(np.remainder(true[k, 2] - true[k - 1, 2] + np.pi, 2 * np.pi) - np.pi)
        measured = steps[k]["imu"]["yaw_cdeg"] / 100
        assert abs(measured - turn) < 1.2 + 0.02 * abs(turn), (k, measured, turn)
    assert abs(steps[1]["imu"]["yaw_cdeg"]) > 1000  # a turn of some 17 degrees, not a rate left at zero


def test_a_demo_with_the_gyro_calibrated_first_replays_as_it_ran(tmp_path):
    """`crawler demo --calibrate-gyro`: the calibration's turns in place go to a log of their own
    (GYRO_CALIBRATION_LOG), the run log starts with the route's initial scan and its start record names the fitted
    scale, so `crawler replay` reads the turns through it and ends where the run's filter ended."""
    need_twin_parts()
    from isas_crawler.runs import demo, headless
    out = tmp_path / "demo"
    m = demo.run_demo(out, particles=100, steps=2, calibrate_gyro=True, gyro_turns=1, gyro_series=1,
                      say=lambda text: None)
    assert m["failure"] is None and m["steps"] == 2 and m["gyro_scale_calibrated"] is not None
    calibration = read_runlog(out / demo.GYRO_CALIBRATION_LOG)
    assert sum(r["type"] == "motion" for r in calibration) >= 10  # a whole turn in place, ~17 degrees a MOVE
    recs = read_runlog(out / headless.RUN_LOG)
    assert [s["motion"] for s in runlog_steps(recs)][:1] == [None]
    assert headless.log_settings(recs)["gyro_calibration"]["scale"] == m["gyro_scale_calibrated"]
    _, again = headless.replay(out / headless.RUN_LOG, particles=100, seed=0)
    assert again["steps"] == 2
    assert abs(again["final_error_m"] - m["final_error_m"]) < 1e-9, (again["final_error_m"], m["final_error_m"])


def test_demo_without_the_firmware_says_which_make_target(tmp_path):
    r = subprocess.run([CRAWLER, "demo", "--firmware", str(tmp_path / "none.elf"), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 1 and "make build" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_gui_logic_drives_the_firmware_in_the_twin(tmp_path):
    need_twin_parts()
    g = GuiLogic(Figure(figsize=(12.5, 7.5)), target="twin", scene=load_scene(default_scene_path()),
                 particles=100, out=tmp_path / "out", speed=4.0)
    try:
        g.on_button("Init Finish")
        g.on_key("up")
        g.on_key("left")
        g.on_key(" ")  # pressed while the twin starts: runs once it is up
        g.wait_idle(90)
        assert g.mode == "slam" and g.snapshot.step == 2, g.messages
        d = g.figure_data()
        world_route = np.array(g.target.twin.world.route)
        assert len(d["true_route"]) == 3
        np.testing.assert_allclose(d["true_route"][-1], world_route[-1][:2])
        assert np.hypot(*(d["true_route"][1] - d["true_route"][0])) > 0.01  # forward moved the true pose
        assert d["error_cm"].max() < 5.0
        g.on_key("escape")
        g.wait_idle(30)
        assert g.mode == "ended" and (tmp_path / "out" / "map.png").is_file()
    finally:
        g.close()
    assert g.target is None  # the twin was stopped


def test_the_twin_target_waits_for_a_twin_slower_than_real_time():
    """On a loaded host the rig's simulated time runs slower than the wall clock (a third of it was seen at load 9
    on the 2-core machine); the twin target's replies are allowed for that (targets.TWIN_REPLY_TIMEOUT_S), so a
    gait that takes longer than the robot's 5 s + 2 x 3.8 s still ends as a MOVE, here with the rig at 0.3 x."""
    from isas_crawler.control import targets
    need_twin_parts()
    t = targets.open_twin(load_scene(default_scene_path()), speed=0.3)
    try:
        assert t.crawler.timeout == targets.TWIN_REPLY_TIMEOUT_S
        result = t.crawler.forward()
        assert result.done == 1 and result.duration > 3.0  # simulated seconds: 12.7 s of wall time at 0.3 x
    finally:
        t.close()
