"""One real window: `crawler gui --target sim` under Xvfb, driven by --script, photographed with `import`."""
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from matplotlib.image import imread

from isas_crawler.plots import EST_COLOUR, TRUE_COLOUR, WALL_COLOUR

ROOT = Path(__file__).resolve().parents[2]
CRAWLER = str(ROOT / ".venv" / "bin" / "crawler")


def start_xvfb():
    """Xvfb on a display number it picks itself (-displayfd): no clash with other X servers or tests."""
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", "1400x900x24", "-nolisten", "tcp"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    assert number.isdigit(), "Xvfb did not report a display"
    return proc, f":{number}"


def wait_for_line(proc, prefix, timeout):
    deadline = time.monotonic() + timeout
    lines = []
    os.set_blocking(proc.stdout.fileno(), False)
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line:
            lines.append(line)
            if line.startswith(prefix):
                return line
        elif proc.poll() is not None:
            break
        else:
            time.sleep(0.05)
    raise AssertionError(f"no {prefix!r} within {timeout} s; stdout {lines}; stderr "
                         f"{proc.stderr.read() if proc.poll() is not None else '(running)'}")


def colour_pixels(img, colour, tol=0.06):
    rgb = np.array([int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    return int(np.all(np.abs(img[..., :3] - rgb) < tol, axis=-1).sum())


def test_gui_window_under_xvfb_shows_map_and_routes(tmp_path):
    assert shutil.which("Xvfb") and shutil.which("import"), "needs xvfb and imagemagick (tools/bootstrap)"
    xvfb, display = start_xvfb()
    gui = None
    try:
        env = dict(os.environ, DISPLAY=display)
        env.pop("MPLBACKEND", None)
        script = ("add click:1.0,0.2 click:1.2,0.2 click:1.2,0.4 save:" + str(tmp_path / "edited.json") +
                  " init up up up left up up right up up space esc")
        gui = subprocess.Popen([CRAWLER, "gui", "--target", "sim", "--particles", "200", "--out", tmp_path / "out",
                                "--script", script], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        # a deadline for a hung window, not a speed figure: the 9 steps take 30-60 s at load 4-6 on 2 cores
        line = wait_for_line(gui, "script done ", timeout=240)
        state = json.loads(line[len("script done "):])
        assert state["mode"] == "ended" and state["steps"] == 9 and state["true_points"] == 10
        shot = tmp_path / "shot.png"
        subprocess.run(["import", "-display", display, "-window", "root", shot], check=True, timeout=30)
        img = imread(shot)
        shutil.copy(shot, "/tmp/app_window_shot.png")
        assert img.shape[0] >= 700 and img[..., :3].std() > 0.1  # not a blank screen
        for colour, least in ((TRUE_COLOUR, 30), (EST_COLOUR, 30), (WALL_COLOUR, 80), ("#000000", 500),
                              ("#2ca02c", 50)):
            assert colour_pixels(img, colour) >= least, colour
        assert len(json.loads((tmp_path / "edited.json").read_text())["walls"]) == 5
        assert (tmp_path / "out" / "map.png").is_file() and (tmp_path / "out" / "run.jsonl").is_file()
        gui.send_signal(signal.SIGTERM)  # the window closes cleanly on SIGTERM
        assert gui.wait(timeout=20) == 0
    finally:
        if gui is not None and gui.poll() is None:
            gui.kill()
            gui.wait(timeout=10)
        if gui is not None:
            gui.stdout.close()
            gui.stderr.close()
        xvfb.terminate()
        xvfb.wait(timeout=10)
