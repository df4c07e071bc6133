"""The GUI's logic (the report's sec. 5), driven by events so it runs headless as well as in a window.

    logic = GuiLogic(Figure(), target="sim")
    logic.on_button("Add Wall"); logic.on_click(0.1, 0.1); ...   # editing: a wall is a polyline of N clicks
    logic.on_button("Init Finish")                                 # editing ends, SLAM starts (worker thread)
    logic.on_key("up"); logic.on_key(" ")                          # queue a motion, execute the queue
    logic.poll()                                                   # the window's timer: take results, redraw

Long work (opening the target, the twin's start, executing motions) runs in one worker thread; `poll()` takes
its results and redraws, so the window never waits on it. Everything shown is inspectable: `mode`, `walls`,
`queue`, `status`, `buttons`, and the artists of `map_view` / `error_view`.
"""
from __future__ import annotations

import json
import queue as queue_mod
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from ..acoustics import DEFAULT_MATERIAL
from ..calibration import default_calibration
from ..runlog import RunLog, read_runlog
from ..sim import Scene, SceneError, load_scene, save_scene
from ..control import Controller, Snapshot, targets
from ..plots import ErrorView, MapView, WALL_COLOUR
from ..runs import headless

KEY_MOTIONS = {"up": "forward", "down": "backward", "left": "turn_left", "right": "turn_right",
               ",": "step_left", ".": "step_right"}
EXECUTE_KEYS = (" ", "space")
END_KEYS = ("escape", "esc")
BUTTONS = ("Add Wall", "Save Map", "Load Map", "Clear", "Init Finish", "Exit")
INIT_DONE = "Init Done"
DEFAULT_VIEW = (-0.2, 2.0, -0.2, 1.5)  # editing area (m) when the scene has no walls yet

# figure layout, in figure coordinates (left, bottom, width, height)
MAP_RECT = (0.05, 0.24, 0.55, 0.70)
ERROR_RECT = (0.67, 0.62, 0.30, 0.30)
INFO_POS = (0.67, 0.53)
WIDGET_ROW = 0.05
WIDGET_H = 0.06


class GuiLogic:
    """State and figure of the GUI. target: "sim", "twin" or a crawler URL (http://…, serial://…)."""

    def __init__(self, figure, target="sim", scene=None, particles=300, seed=0, out="out/gui",
                 map_file="scene.json", password=None, firmware=None, rig=None, speed=1.0, calibration=None,
                 widgets=True, replay=None, gyro=None):
        self.fig = figure
        self.target_name = target
        self.replay_log = replay  # a run log: Init Finish replays it instead of driving a target
        # the controller predicts with the IMU's turn after each MOVE; None: as crawler sim does (headless.DEFAULT_GYRO),
        # and for a replay as the log's run did
        self.gyro = headless.DEFAULT_GYRO if gyro is None else bool(gyro)
        self.particles = int(particles)
        self.seed = int(seed)
        self.out = Path(out)
        self.map_file = str(map_file)
        self.password, self.firmware, self.rig, self.speed = password, firmware, rig, speed
        self.calibration = calibration or default_calibration()
        self.vertices_per_wall = 3
        self.mode = "edit"           # edit → starting → slam (⇄ busy) → ended; closed after Exit
        self.adding = False
        self.pending: list[list[float]] = []
        self.walls: list[list[list[float]]] = []
        self.start = (0.3, 0.3, 0.0)
        self.scene_name = "edited"
        self.scene_extra: dict = {}
        # the acoustics of the loaded scene, kept through a re-save: a material per wall (None: the scene's), the
        # scene's material and air temperature (sim.Scene); a wall added in the editor has the scene's material
        self.wall_materials: list = []
        self.scene_material = DEFAULT_MATERIAL
        self.scene_temperature_c = None
        self.queue: list[str] = []
        self.status = ""
        self.messages: list[str] = []  # every status line, oldest first (tests and the log read them)
        self.snapshot: Snapshot | None = None
        self.controller: Controller | None = None
        self.target: targets.Target | None = None
        self.outputs: dict = {}
        self.closed = False
        self._runlog = None
        self._worker: threading.Thread | None = None
        self._results: queue_mod.Queue = queue_mod.Queue()
        self._stop_after_step = threading.Event()
        self._execute_when_idle = False
        self._work_label = ""
        self._work_t0 = 0.0
        self._dirty = True
        if replay is not None:
            self.target_name = "replay"
            t, log_scene, start = targets.open_replay(replay, self.calibration)  # checks the log now
            self.gyro = headless.replay_gyro(replay, t.crawler, read_runlog(replay), gyro)
            scene = log_scene or scene
        if scene is not None:
            self._set_scene(scene)
        if replay is not None:
            self.start = start
        self._build_figure(widgets)
        self.say(self._intro())
        self.redraw()

    # ---- figure --------------------------------------------------------------------------------------------
    def _build_figure(self, widgets):
        fig = self.fig
        self.ax_map = fig.add_axes(MAP_RECT)
        self.ax_err = fig.add_axes(ERROR_RECT)
        self.map_view = MapView(self.ax_map, title="scene editor")
        self.error_view = ErrorView(self.ax_err)
        (self.pending_line,) = self.ax_map.plot([], [], "--o", color=WALL_COLOUR, markersize=4, zorder=7)
        (self.start_marker,) = self.ax_map.plot([], [], ">", color="#2a9d8f", markersize=9, zorder=8)
        self.info = fig.text(INFO_POS[0], INFO_POS[1], "", va="top", ha="left", fontsize=9, family="monospace")
        self.status_text = fig.text(0.05, 0.145, "", va="top", ha="left", fontsize=9, color="#333333")
        self.buttons, self.text_boxes = {}, {}
        if widgets:
            from matplotlib.widgets import Button, TextBox
            x = 0.05
            self.text_boxes["vertices"] = TextBox(fig.add_axes((x + 0.10, WIDGET_ROW, 0.04, WIDGET_H)),
                                                  "vertices of walls ", initial=str(self.vertices_per_wall))
            self.text_boxes["vertices"].on_submit(self.set_vertices)
            x += 0.16
            for name in BUTTONS:
                b = Button(fig.add_axes((x, WIDGET_ROW, 0.075, WIDGET_H)), name)
                b.on_clicked(lambda _event, n=name: self.on_button(n))
                self.buttons[name] = b
                x += 0.08
            self.text_boxes["map file"] = TextBox(fig.add_axes((x + 0.06, WIDGET_ROW, 0.13, WIDGET_H)),
                                                  "map file ", initial=self.map_file)
            self.text_boxes["map file"].on_submit(self.set_map_file)

    def button_label(self, name) -> str:
        b = self.buttons.get(name)
        return b.label.get_text() if b is not None else (INIT_DONE if name == "Init Finish" and
                                                         self.mode != "edit" else name)

    # ---- handlers ------------------------------------------------------------------------------------------
    def on_key(self, key) -> None:
        if key is None or self.closed:
            return
        if key in KEY_MOTIONS:
            if self.mode == "edit":
                self.say("editing: press Init Finish first, then drive with the arrow keys")
                return
            if self.mode in ("ended", "ending"):
                self.say("the run has ended (Esc); Exit closes the window")
                return
            self.queue.append(KEY_MOTIONS[key])
            self.say(f"queued {KEY_MOTIONS[key]} ({len(self.queue)} in the queue; space executes)")
        elif key in EXECUTE_KEYS:
            self.execute()
        elif key in END_KEYS:
            self.end()
        self._dirty = True

    def on_click(self, x, y) -> None:
        """A click in the map axes at world (x, y) metres; None outside the axes."""
        if x is None or y is None or self.closed:
            return
        if self.mode != "edit" or not self.adding:
            return
        self.pending.append([float(x), float(y)])
        if len(self.pending) >= self.vertices_per_wall:
            self.walls.append(self.pending)
            self.wall_materials.append(None)
            self.say(f"wall {len(self.walls)} added ({len(self.pending)} vertices)")
            self.pending, self.adding = [], False
        else:
            self.say(f"Add Wall: vertex {len(self.pending)} of {self.vertices_per_wall}")
        self._dirty = True

    def on_button(self, name, path=None) -> None:
        if self.closed:
            return
        name = INIT_DONE if name == "Init Finish" and self.mode != "edit" else name
        handler = {"Add Wall": self._add_wall, "Save Map": lambda: self.save_map(path),
                   "Load Map": lambda: self.load_map(path), "Clear": self._clear, "Init Finish": self.init_finish,
                   INIT_DONE: lambda: self.say("SLAM is running: drive with the arrow keys, space executes"),
                   "Exit": self.exit}.get(name)
        if handler is None:
            self.say(f"unknown button {name!r}")
            return
        handler()
        self._dirty = True

    def set_vertices(self, text) -> None:
        try:
            n = int(str(text).strip())
            if n < 2:
                raise ValueError
        except ValueError:
            if "vertices" in self.text_boxes:
                self.text_boxes["vertices"].set_val(str(self.vertices_per_wall))
            self.say(f"vertices of walls: {text!r} is not a whole number >= 2; keeping {self.vertices_per_wall}")
            return
        self.vertices_per_wall = n
        self.say(f"a wall now takes {n} vertices")

    def set_map_file(self, text) -> None:
        self.map_file = str(text).strip() or self.map_file

    # ---- editing -------------------------------------------------------------------------------------------
    def _add_wall(self):
        if self.mode != "edit":
            self.say("the scene is fixed once SLAM runs")
            return
        self.adding, self.pending = True, []
        self.say(f"Add Wall: click {self.vertices_per_wall} vertices in the map")

    def _clear(self):
        if self.mode == "edit":
            self.walls, self.pending, self.adding = [], [], False
            self.wall_materials = []
            self.say("scene cleared")
        else:
            self.queue.clear()
            self.say("motion queue cleared")

    def scene(self) -> Scene:
        materials = (list(self.wall_materials) + [None] * len(self.walls))[:len(self.walls)]
        return Scene(self.scene_name, [np.asarray(w, float) for w in self.walls], tuple(self.start),
                     dict(self.scene_extra), materials=materials if any(materials) else [],
                     material=self.scene_material, temperature_c=self.scene_temperature_c)

    def save_map(self, path=None) -> Path | None:
        p = Path(path or self.map_file)
        try:
            save_scene(self.scene(), p)
        except OSError as e:
            self.say(f"Save Map: cannot write {p} ({e.strerror}); nothing changed")
            return None
        self.say(f"saved {len(self.walls)} walls to {p}")
        return p

    def load_map(self, path=None) -> bool:
        if self.mode != "edit":
            self.say("Load Map: only while editing (before Init Finish)")
            return False
        p = Path(path or self.map_file)
        try:
            scene = load_scene(p)
        except SceneError as e:
            self.say(f"Load Map: {e}; the current scene is kept")
            return False
        self._set_scene(scene)
        self.say(f"loaded {p}: {len(self.walls)} walls, start {tuple(round(v, 3) for v in self.start)}")
        self._fit_editor()
        return True

    def _set_scene(self, scene):
        self.walls = [np.asarray(w, float).tolist() for w in scene.walls]
        self.start = tuple(float(v) for v in scene.start)
        self.scene_name = scene.name
        self.scene_extra = dict(scene.extra)
        self.wall_materials = [scene.materials[i] if i < len(scene.materials) else None
                               for i in range(len(scene.walls))]
        self.scene_material = scene.material
        self.scene_temperature_c = scene.temperature_c
        self.pending, self.adding = [], False

    def _fit_editor(self):
        if self.walls:
            pts = np.concatenate([np.asarray(w) for w in self.walls] + [np.asarray([self.start[:2]])])
            lo, hi = pts.min(0) - 0.2, pts.max(0) + 0.2
            self.ax_map.set_xlim(lo[0], hi[0])
            self.ax_map.set_ylim(lo[1], hi[1])
        else:
            self.ax_map.set_xlim(*DEFAULT_VIEW[:2])
            self.ax_map.set_ylim(*DEFAULT_VIEW[2:])

    # ---- SLAM ----------------------------------------------------------------------------------------------
    def init_finish(self) -> None:
        if self.mode != "edit":
            return
        if self.adding and self.pending:
            self.say(f"Init Finish: the unfinished wall ({len(self.pending)} vertices) is dropped")
        self.adding, self.pending = False, []
        self.mode = "starting"
        if "Init Finish" in self.buttons:
            self.buttons["Init Finish"].label.set_text(INIT_DONE)
        self.map_view.ax.set_title("map of the best particle", fontsize=10)
        what = {"sim": "the simulated crawler", "twin": "the digital twin (firmware in simavr)",
                "replay": f"the replay of {self.replay_log}"}.get(self.target_name,
                                                                  f"the crawler at {self.target_name}")
        self._start_work(f"starting {what}", self._open_and_start)

    def _open_and_start(self):
        scene = self.scene()
        self.out.mkdir(parents=True, exist_ok=True)
        self._runlog = RunLog(self.out / headless.RUN_LOG)
        self._runlog.write("start", target=self.target_name, scene=scene.to_dict(), seed=self.seed,
                           particles=self.particles, gyro=self.gyro, source="gui")
        if self.replay_log is not None:
            t, _scene, _start = targets.open_replay(self.replay_log, self.calibration)
        elif self.target_name == "sim":
            t = targets.open_sim(scene, self.seed, self.calibration, log=self._runlog)
        elif self.target_name == "twin":
            t = targets.open_twin(scene, self.seed, self.speed, self.firmware, self.rig, self.calibration,
                                  log=self._runlog)
        else:
            t = targets.open_url(self.target_name, self.password, self.calibration, log=self._runlog)
        self.target = t
        # a real robot's map frame starts at the origin (the report's convention); sim and twin use the scene's
        start = self.start if t.truth is not None else (0.0, 0.0, 0.0)
        slam = headless.make_slam(self.particles, self.calibration, start, self.walls if t.truth else None,
                              seed=self.seed)
        self.controller = Controller(t.crawler, slam, self.calibration, truth=t.truth,
                                     walls=self.walls if t.truth else None, gyro=self.gyro)
        headless.record_frames(self.controller)
        self.controller.start()
        if t.kind == "replay":
            # the recorded motions are the queue: they run at once, step by step, as they did live
            self.queue = list(t.crawler.motions)
            self._execute_when_idle = True
        return ("started", t.description)

    def execute(self) -> None:
        if self.mode in ("edit", "ended", "closed"):
            self.say("nothing to execute: " + ("press Init Finish first" if self.mode == "edit" else "the run ended"))
            return
        if self._busy():
            self._execute_when_idle = True
            self.say("busy: the queue runs when the current work is done")
            return
        if not self.queue:
            self.say("the queue is empty: queue motions with ↑ ↓ ← → , .")
            return
        motions, self.queue = list(self.queue), []
        self.controller.enqueue(*motions)
        self._stop_after_step.clear()
        self._start_work(f"executing {len(motions)} motions", self._run_queue)

    def _run_queue(self):
        def step(ctl):
            self._results.put(("snapshot", ctl.snapshot()))
        self.controller.execute(on_step=step, should_stop=self._stop_after_step.is_set)
        return ("executed", None)

    def end(self) -> None:
        """Esc: stop driving, show the routes, write the figures, metrics and run log to `out`."""
        if self.mode in ("edit", "ended", "closed", "starting", "ending"):
            if self.mode in ("edit", "starting"):
                self.say("Esc ends a run: it has not started yet")
            return
        self._stop_after_step.set()
        self._execute_when_idle = False
        self.mode = "ending"
        self._start_work("ending: writing the figures", self._finish, wait=True)

    def _finish(self):
        ctl = self.controller
        metrics = ctl.metrics(seed=self.seed, target=self.target_name, source="gui",
                              **headless.map_metrics(ctl.slam, ctl.walls, published=ctl.published_map()))
        paths = headless.write_outputs(self.out, ctl, metrics, "gui")
        if self._runlog is not None:
            self._runlog.close()
        paths["log"] = self.out / headless.RUN_LOG
        return ("ended", {k: str(v) for k, v in paths.items()} | {"metrics_values": metrics})

    def exit(self) -> None:
        """Exit: stop any work after its current step, close the target (the twin stops), close the window."""
        self._stop_after_step.set()
        if self._worker is not None:
            self._worker.join(timeout=60)
        self._close_target()
        self.closed = True
        self.mode = "closed"
        self.say("bye")
        closer = getattr(self, "close_window", None)
        if closer:
            closer()

    def _close_target(self):
        if self.target is not None:
            try:
                self.target.close()
            except Exception as e:
                self.say(f"closing the target: {e}")
            self.target = None
        if self._runlog is not None:
            self._runlog.close()

    # ---- the worker ----------------------------------------------------------------------------------------
    def _busy(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    def _start_work(self, label, fn, wait=False):
        if self._busy():
            if not wait:
                self.say("busy")
                return
            # Esc during a run: queue the finish behind the current work
            prev, prev_fn = self._worker, fn
            fn = lambda: (prev.join(), prev_fn())[1]  # noqa: E731
        self._work_label, self._work_t0 = label, time.monotonic()
        self.say(label + " …")

        def run():
            try:
                self._results.put(("done", fn()))
            except Exception as e:
                self._results.put(("error", (label, e, traceback.format_exc())))

        self._worker = threading.Thread(target=run, name="gui-worker", daemon=True)
        self._worker.start()

    def poll(self) -> bool:
        """Take the worker's results and redraw what changed; returns True while work is running."""
        while True:
            try:
                kind, value = self._results.get_nowait()
            except queue_mod.Empty:
                break
            self._dirty = True
            if kind == "snapshot":
                self.snapshot = value
            elif kind == "done":
                self._done(*value)
            elif kind == "error":
                label, e, _tb = value
                self.say(f"{label} failed: {e}")
                if self.mode == "starting":
                    self.mode = "edit"
                    if "Init Finish" in self.buttons:
                        self.buttons["Init Finish"].label.set_text("Init Finish")
                    self._close_target()
                elif self.mode == "ending":
                    self.mode = "slam"
                elif self.controller is not None:
                    # the failed motion is gone (it may have run); the ones behind it go back to the queue
                    self.queue = list(self.controller.queue) + self.queue
                    self.controller.clear_queue()
                    self.snapshot = self.controller.snapshot()
        busy = self._busy()
        if not busy and self._execute_when_idle:
            self._execute_when_idle = False
            if self.mode == "slam" and self.queue:
                self.execute()
                busy = self._busy()
        if busy:
            at = f", step {self.snapshot.step}" if self.snapshot is not None and self.mode == "slam" else ""
            self.status_text.set_text(f"{self._work_label} … {time.monotonic() - self._work_t0:4.1f} s{at}")
            self._dirty = True
        if self._dirty:
            self.redraw()
        return busy

    def _done(self, what, value):
        if what == "started":
            self.mode = "slam"
            self.snapshot = self.controller.snapshot()
            no_truth = "" if self.target.truth else "; a real robot has no ground truth: no true route is shown"
            self.say(f"SLAM running on {value}{no_truth}. ↑ ↓ ← → , . queue motions, space executes, Esc ends")
        elif what == "executed":
            self.snapshot = self.controller.snapshot()
            e = self.snapshot.errors
            err = f", error {100 * e[-1]:.1f} cm" if e is not None and len(e) else ""
            self.say(f"step {self.snapshot.step} done{err}; queue {len(self.queue)}")
        elif what == "ended":
            self.mode = "ended"
            self.outputs = value
            self.snapshot = self.controller.snapshot()
            self.map_view.ax.set_title("routes: true (red), estimated (blue)", fontsize=10)
            self.say(f"run ended after {self.snapshot.step} steps; figures and run log in {self.out}/")

    def wait_idle(self, timeout=60.0) -> None:
        """Poll until no work runs (for scripts and tests); TimeoutError after `timeout` s."""
        deadline = time.monotonic() + timeout
        while self.poll():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self._work_label} still running after {timeout} s")
            time.sleep(0.02)
        self.poll()

    # ---- drawing -------------------------------------------------------------------------------------------
    def say(self, text) -> None:
        self.status = text
        self.messages.append(text)
        self._dirty = True

    def _intro(self):
        if self.replay_log is not None:
            return f"replay of {self.replay_log}: Init Finish runs its motions through the SLAM again."
        kind = {"sim": "simulation", "twin": "digital twin"}.get(self.target_name, f"robot at {self.target_name}")
        return (f"target: {kind}. Edit the scene (Add Wall, Save/Load Map, Clear), then Init Finish. "
                + ("" if self.target_name in ("sim", "twin") else "A real robot has no true route."))

    def redraw(self) -> None:
        self._dirty = False
        snap = self.snapshot
        if self.mode == "edit" or snap is None:
            self.map_view.set_walls(self.walls)
            self.pending_line.set_data([p[0] for p in self.pending], [p[1] for p in self.pending])
            self.start_marker.set_data([self.start[0]], [self.start[1]])
            if self.map_view._limits is None:
                self._fit_editor()
                self.map_view._limits = "editor"
        else:
            self.pending_line.set_data([], [])
            self.start_marker.set_data([], [])
            self.map_view.update(snap, show_particles=self.mode != "ended")
            truth_text = "no true route: a real robot has no ground truth" if (
                self.target is None or self.target.truth is None) else "no true route yet"
            self.error_view.update(snap.errors, truth_text)
        self.info.set_text(self._info_text())
        if not self._busy():
            self.status_text.set_text(self.status)
        canvas = self.fig.canvas
        if canvas is not None:
            canvas.draw_idle()

    def _info_text(self) -> str:
        lines = [f"mode      {self.mode}", f"target    {self.target_name}", f"walls     {len(self.walls)}"]
        if self.controller is not None:
            s = self.snapshot
            lines += [f"particles {self.particles}", f"steps     {s.step if s else 0}",
                      f"Neff      {s.neff:.2f}" if s else ""]
            if s is not None and s.errors is not None and len(s.errors):
                lines.append(f"error     {100 * s.errors[-1]:.1f} cm (max {100 * s.errors.max():.1f})")
            elif self.target is not None and self.target.truth is None:
                lines.append("no true route (real robot)")
        q = self.queue
        lines.append(f"queue ({len(q)}): " + (" ".join(_SHORT[m] for m in q[-24:]) if q else "empty"))
        lines.append("keys: ↑ fwd ↓ back ← ↺ → ↻ , ⇠ . ⇢")
        lines.append("space: execute  Esc: end")
        return "\n".join(lines)

    def figure_data(self) -> dict:
        """What the figure shows, as arrays (for tests and scripts)."""
        if self._dirty:
            self.redraw()
        mv = self.map_view
        return {"walls": [seg.tolist() for seg in mv.walls.get_segments()],
                "true_route": np.asarray(mv.true_route.get_xydata()),
                "est_route": np.asarray(mv.est_route.get_xydata()),
                "particles": np.asarray(mv.particles.get_xydata()),
                "error_cm": np.asarray(self.error_view.line.get_ydata()),
                "map": np.asarray(mv.image.get_array()),
                "pending": np.asarray(self.pending_line.get_xydata()),
                "info": self.info.get_text(), "status": self.status_text.get_text()}

    def close(self) -> None:
        if not self.closed:
            self._stop_after_step.set()
            if self._worker is not None:
                self._worker.join(timeout=60)
            self._close_target()
            self.closed = True


_SHORT = {"forward": "↑", "backward": "↓", "turn_left": "←", "turn_right": "→", "step_left": ",", "step_right": "."}


def dump_state(logic: GuiLogic) -> str:
    """The logic's state as JSON (the window's --script prints it at the end)."""
    d = logic.figure_data()
    return json.dumps({"mode": logic.mode, "walls": len(logic.walls), "steps": logic.snapshot.step
                       if logic.snapshot else 0, "true_points": len(d["true_route"]),
                       "est_points": len(d["est_route"]), "outputs": logic.outputs.get("map")})
