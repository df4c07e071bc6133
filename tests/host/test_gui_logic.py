"""The GUI's logic, headless: injected key, mouse and button events; the map and routes checked in the figure."""
import json

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.figure import Figure

from isas_crawler.gui.logic import INIT_DONE, GuiLogic
from isas_crawler.runlog import read_runlog, steps as runlog_steps
from isas_crawler.sim import default_scene_path, load_scene


def new_logic(tmp_path, scene="table", **kw):
    sc = load_scene(default_scene_path()) if scene == "table" else scene
    kw.setdefault("particles", 100)
    return GuiLogic(Figure(figsize=(12.5, 7.5)), target=kw.pop("target", "sim"), scene=sc, out=tmp_path / "out",
                    map_file=tmp_path / "scene.json", **kw)


def draw_wall(logic, *points):
    logic.on_button("Add Wall")
    for x, y in points:
        logic.on_click(x, y)


def test_draw_walls_with_the_vertices_field(tmp_path):
    g = new_logic(tmp_path, scene=None)
    assert g.walls == [] and g.vertices_per_wall == 3
    g.on_click(0.5, 0.5)  # not adding: a click alone does nothing
    assert g.walls == []
    draw_wall(g, (0.0, 0.0), (1.0, 0.0))
    assert g.walls == [] and g.figure_data()["pending"].tolist() == [[0.0, 0.0], [1.0, 0.0]]
    g.on_click(1.0, 1.0)
    assert g.walls == [[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]]
    g.redraw()
    segs = g.figure_data()["walls"]
    assert segs == [[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]]
    assert len(g.figure_data()["pending"]) == 0
    g.set_vertices("2")
    draw_wall(g, (0.2, 0.8), (0.6, 0.8))
    assert g.walls[-1] == [[0.2, 0.8], [0.6, 0.8]]
    g.set_vertices("one")  # bad input: a clear message, the value kept
    assert g.vertices_per_wall == 2 and "not a whole number" in g.status
    assert g.text_boxes["vertices"].text == "2"
    g.set_vertices("1")
    assert g.vertices_per_wall == 2


def test_save_clear_load_keeps_walls_start_and_unknown_keys(tmp_path):
    g = new_logic(tmp_path)
    n0 = len(g.walls)
    draw_wall(g, (1.0, 0.2), (1.2, 0.2), (1.2, 0.4))
    path = g.save_map()
    saved = json.loads(path.read_text())
    assert len(saved["walls"]) == n0 + 1 and saved["walls"][-1] == [[1.0, 0.2], [1.2, 0.2], [1.2, 0.4]]
    assert saved["start"] == list(load_scene(default_scene_path()).start)
    assert "description" in saved  # an unknown key of the loaded scene survives the round trip
    g.on_button("Clear")
    g.redraw()
    assert g.walls == [] and g.figure_data()["walls"] == []
    g.on_button("Load Map")
    g.redraw()
    assert len(g.walls) == n0 + 1 and len(g.figure_data()["walls"]) == n0 + 1
    assert g.walls[-1] == [[1.0, 0.2], [1.2, 0.2], [1.2, 0.4]]


def test_load_of_a_bad_file_keeps_the_scene(tmp_path):
    g = new_logic(tmp_path)
    walls = [list(w) for w in g.walls]
    bad = tmp_path / "bad.json"
    bad.write_text('{"walls": [[[0, 0]]]}')
    assert not g.load_map(bad)
    assert "at least two" in g.status and g.walls == walls
    assert not g.load_map(tmp_path / "missing.json")
    assert "cannot read" in g.status and g.walls == walls
    assert g.save_map(tmp_path / "no" / "such" / "dir.json") is None
    assert "cannot write" in g.status


def test_keys_queue_and_space_executes_after_init(tmp_path):
    g = new_logic(tmp_path)
    g.on_key("up")
    assert g.queue == [] and "Init Finish first" in g.status
    g.on_button("Init Finish")
    assert g.button_label("Init Finish") == INIT_DONE
    g.wait_idle(30)
    assert g.mode == "slam"
    for k in ("up", "up", "left", "up", ",", ".", "down", "right"):
        g.on_key(k)
    assert g.queue == ["forward", "forward", "turn_left", "forward", "step_left", "step_right", "backward",
                       "turn_right"]
    g.redraw()
    assert "queue (8)" in g.figure_data()["info"]
    g.on_key(" ")
    g.wait_idle(30)
    assert g.queue == [] and g.snapshot.step == 8
    d = g.figure_data()
    crawler = g.target.crawler
    # the true route drawn is the simulated crawler's own path, one pose per step
    np.testing.assert_allclose(d["true_route"], crawler.true_path[:, :2])
    assert d["est_route"].shape == (9, 2)
    np.testing.assert_allclose(d["est_route"][-1], g.controller.slam.estimate[:2])  # the weighted mean pose
    assert len(d["particles"]) == 100
    assert len(d["error_cm"]) == 9 and d["error_cm"][0] == 0.0 and d["error_cm"].max() < 15.0
    err = np.hypot(*(d["true_route"] - d["est_route"]).T) * 100
    np.testing.assert_allclose(d["error_cm"], err)
    # the map image is the best particle's ML map with walls seen (black) and free space (white)
    img = d["map"]
    assert img.shape[:2] == g.controller.slam.grid.shape
    assert (img == 0).all(axis=-1).any() and (img == 1).all(axis=-1).any()
    # a second batch continues the same run
    g.on_key("up")
    g.on_key("space")
    g.wait_idle(30)
    assert g.snapshot.step == 9 and len(g.figure_data()["true_route"]) == 10


def test_escape_ends_shows_routes_and_writes_outputs(tmp_path):
    g = new_logic(tmp_path)
    g.on_button("Init Finish")
    for _ in range(4):
        g.on_key("up")
    g.on_key(" ")
    g.wait_idle(30)
    g.on_key("escape")
    g.wait_idle(30)
    assert g.mode == "ended"
    d = g.figure_data()
    assert len(d["particles"]) == 0 and len(d["true_route"]) == len(d["est_route"]) >= 2
    out = tmp_path / "out"
    for f in ("map.png", "routes.png", "error.png", "metrics.json", "run.jsonl"):
        assert (out / f).stat().st_size > 0, f
    m = json.loads((out / "metrics.json").read_text())
    assert m["particles"] == 100 and m["steps"] == len(d["est_route"]) - 1
    assert 0 <= m["mean_error_m"] <= m["max_error_m"] < 0.2
    steps = runlog_steps(read_runlog(out / "run.jsonl"))
    assert [s["motion"] for s in steps] == [None] + ["forward"] * m["steps"]
    g.on_key("up")
    assert g.queue == [] and "ended" in g.status
    g.on_button("Exit")
    assert g.closed and g.target is None


def test_gyro_option_gives_the_slam_the_imu_turn_after_each_motion(tmp_path):
    """--gyro: the controller reads the IMU after each motion's scan, the run log holds those replies, and the
    metrics say the run used the gyro; the IMU's turn is the simulated crawler's measured turn."""
    g = new_logic(tmp_path, gyro=True)
    g.on_button("Init Finish")
    g.wait_idle(30)
    g.on_key("left")
    g.on_key("up")
    g.on_key(" ")
    g.wait_idle(30)
    assert g.controller.gyro is True and g.snapshot.step == 2
    g.on_key("escape")
    g.wait_idle(30)
    out = tmp_path / "out"
    assert json.loads((out / "metrics.json").read_text())["gyro"] is True
    steps = runlog_steps(read_runlog(out / "run.jsonl"))
    assert [s["motion"] for s in steps] == [None, "turn_left", "forward"]
    assert all("imu" in s for s in steps[1:])
    true = np.array([s["true_pose"] for s in steps])
    turn = np.degrees(true[1, 2] - true[0, 2])
    assert abs(steps[1]["imu"]["yaw_cdeg"] / 100 - turn) < 1.5  # the gyro's 0.3 degrees, within 5 sigma


def test_clear_after_init_empties_the_queue_and_editing_is_locked(tmp_path):
    g = new_logic(tmp_path)
    g.on_button("Init Finish")
    g.wait_idle(30)
    n = len(g.walls)
    g.on_button("Add Wall")
    g.on_click(0.1, 0.1)
    assert len(g.walls) == n and "fixed" in g.status
    assert not g.load_map(tmp_path / "x.json")
    g.on_key("up")
    g.on_key("up")
    g.on_button("Clear")
    assert g.queue == []
    g.on_key(" ")
    assert "empty" in g.status
    g.close()


def test_a_robot_url_has_no_true_route(tmp_path, yun):
    robot = yun()
    g = new_logic(tmp_path, target=robot.url, particles=50)
    assert "no true route" in g.status
    g.on_button("Init Finish")
    g.wait_idle(30)
    assert g.mode == "slam" and "no ground truth" in g.status
    g.on_key("up")
    g.on_key("left")
    g.on_key(" ")
    g.wait_idle(30)
    d = g.figure_data()
    assert len(d["true_route"]) == 0 and len(d["est_route"]) == 3 and len(d["error_cm"]) == 0
    assert "no true route" in g.error_view.note.get_text()
    assert sum(line.upper().startswith("MOVE") for line in robot.lines) == 2  # the motions went over HTTP
    g.on_key("escape")
    g.wait_idle(30)
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["final_error_m"] is None and m["steps"] == 2
    g.close()


def test_an_unreachable_robot_fails_clearly_and_editing_goes_on(tmp_path):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    g = new_logic(tmp_path, target=f"http://127.0.0.1:{port}")
    g.on_button("Init Finish")
    g.wait_idle(30)
    assert g.mode == "edit" and "failed" in g.status
    assert g.button_label("Init Finish") == "Init Finish"
    draw_wall(g, (0, 0), (1, 0), (1, 1))  # still editable
    assert len(g.walls) == len(load_scene(default_scene_path()).walls) + 1
    g.close()


@pytest.mark.parametrize("key", ["a", "f5", None])
def test_other_keys_are_ignored(tmp_path, key):
    g = new_logic(tmp_path)
    g.on_key(key)
    assert g.queue == [] and g.mode == "edit"


def test_escape_while_executing_stops_after_the_current_motion(tmp_path):
    g = new_logic(tmp_path)
    g.on_button("Init Finish")
    g.wait_idle(30)
    for _ in range(30):
        g.on_key("up")
    g.on_key(" ")
    g.on_key("escape")
    g.wait_idle(30)
    assert g.mode == "ended" and g.snapshot.step < 30
    d = g.figure_data()
    assert len(d["true_route"]) == len(d["est_route"]) == g.snapshot.step + 1
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["steps"] == g.snapshot.step
    g.close()


def test_a_rejected_motion_is_reported_and_the_rest_stays_queued(tmp_path, yun):
    robot = yun()
    g = new_logic(tmp_path, target=robot.url, particles=20)
    g.on_button("Init Finish")
    g.wait_idle(30)
    g.on_key("up")
    g.on_key("left")
    robot.force["MOVE"] = "busy"  # the firmware refuses the MOVE (a gait still running)
    g.on_key(" ")
    g.wait_idle(30)
    assert "failed" in g.status and "busy" in g.status.lower()
    assert g.queue == ["turn_left"] and g.snapshot.step == 0  # never retried, nothing lost behind it
    del robot.force["MOVE"]
    g.on_key(" ")
    g.wait_idle(30)
    assert g.queue == [] and g.snapshot.step == 1
    g.close()


def test_replay_in_the_window_runs_the_recorded_motions(tmp_path):
    from isas_crawler.runs.headless import simulate
    from isas_crawler.sim import load_route
    scene = load_scene(default_scene_path())
    route = load_route(default_scene_path().with_name("table.route.json"))[:15]
    ctl, m = simulate(scene, route, 100, 0, out=tmp_path / "sim")
    g = GuiLogic(Figure(figsize=(12.5, 7.5)), scene=None, particles=100, out=tmp_path / "out",
                 replay=tmp_path / "sim" / "run.jsonl")
    assert g.mode == "edit" and len(g.walls) == len(scene.walls) and "replay" in g.status
    g.on_button("Init Finish")
    g.wait_idle(60)
    assert g.mode == "slam" and g.snapshot.step == 15 and g.queue == []
    d = g.figure_data()
    np.testing.assert_allclose(d["true_route"], np.array(ctl.true_route)[:, :2])
    # same motions, scans and seed as the simulated run: the same estimate
    np.testing.assert_allclose(d["est_route"], np.array(ctl.est_route)[:, :2])
    g.close()


def test_the_gyro_defaults_as_in_crawler_sim_and_for_a_replay_as_its_run_did(tmp_path):
    """No --gyro/--no-gyro: a live target predicts with the IMU (headless.DEFAULT_GYRO, as crawler sim and demo
    do), a replayed log as its run did; the GUI's own log says which, so `crawler replay` of it does the same; a
    gyro asked of a log without IMU replies is refused before the window opens."""
    from isas_crawler.runs.headless import DEFAULT_GYRO, ReplayError, log_settings, simulate
    from isas_crawler.sim import load_route
    assert new_logic(tmp_path).gyro is DEFAULT_GYRO is True
    assert new_logic(tmp_path, gyro=False).gyro is False
    scene = load_scene(default_scene_path())
    route = load_route(default_scene_path().with_name("table.route.json"))[:2]
    for gyro in (True, False):
        simulate(scene, route, 50, 0, out=tmp_path / f"sim{gyro}", gyro=gyro)
        log = tmp_path / f"sim{gyro}" / "run.jsonl"
        g = GuiLogic(Figure(figsize=(12.5, 7.5)), particles=50, out=tmp_path / f"gui{gyro}", replay=log)
        assert g.gyro is gyro
        g.on_button("Init Finish")
        g.wait_idle(60)
        assert g.controller.gyro is gyro and g.snapshot.step == 2
        g.on_key("escape")
        g.wait_idle(30)
        assert log_settings(read_runlog(tmp_path / f"gui{gyro}" / "run.jsonl"))["gyro"] is gyro
    with pytest.raises(ReplayError, match="no IMU replies"):
        GuiLogic(Figure(figsize=(12.5, 7.5)), particles=50, out=tmp_path / "x", replay=tmp_path / "simFalse" /
                 "run.jsonl", gyro=True)


def test_a_re_saved_scene_keeps_its_wall_materials_and_temperature(tmp_path):
    from isas_crawler.sim import SCENES_DIR
    slanted = load_scene(SCENES_DIR / "slanted.json")
    assert slanted.materials[1] == "rough" and slanted.temperature_c == 24.0
    g = new_logic(tmp_path, scene=slanted)
    draw_wall(g, (0.3, 1.2), (0.5, 1.2), (0.5, 1.4))  # a new wall: the scene's material
    saved = load_scene(g.save_map())
    assert [saved.wall_material(i) for i in range(3)] == ["smooth", "rough", "smooth"]
    assert saved.material == slanted.material and saved.temperature_c == 24.0
    assert json.loads((tmp_path / "scene.json").read_text())["walls"][1]["material"] == "rough"
    g.on_button("Clear")
    g.on_button("Load Map")
    assert load_scene(g.save_map(tmp_path / "again.json")).materials[:2] == [None, "rough"]
