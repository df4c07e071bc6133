"""The crawler command: help, call, status, calibrate, and the subpackages' plug-in registration."""
import json
import sys

import numpy as np
import pytest

import isas_crawler
from isas_crawler import calibration, cli


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_everywhere(capsys):
    for argv in ([], ["call"], ["status"], ["calibrate"], ["calibrate", "sonar"], ["calibrate", "gait"],
                 ["calibrate", "gyro"]):
        with pytest.raises(SystemExit) as e:
            cli.main([*argv, "--help"])
        assert e.value.code == 0
        assert "usage: crawler" in capsys.readouterr().out
    code, out, _ = run(capsys)
    assert code == 2 and "call" in out and "calibrate" in out


def test_call_and_status_over_rest(capsys, yun, tmp_path):
    y = yun(password="pw")
    code, out, _ = run(capsys, "call", y.url, "US,1,4", "--password", "pw", "--log", str(tmp_path / "l.jsonl"))
    reply = json.loads(out)
    assert code == 0 and reply["us"] == 1 and len(reply["mm"]) == 4
    assert y.lines == ["us/1/4\r\n"]
    assert any(r["type"] == "reply" for r in isas_crawler.read_runlog(tmp_path / "l.jsonl"))
    code, out, _ = run(capsys, "status", y.url, "--password", "pw")
    assert code == 0 and out.startswith("firmware sim")
    code, _, err = run(capsys, "status", y.url)
    assert code == 1 and "AuthError" in err


def test_call_twin_reads_the_environment(capsys, yun, monkeypatch):
    y = yun()
    monkeypatch.setenv("ISAS_TWIN_URL", y.url + "/arduino/")
    code, out, _ = run(capsys, "call", "twin-url", "status")
    assert code == 0 and json.loads(out)["fw"] == "sim"


def test_call_over_a_serial_device(capsys, pty_firmware):
    fw = pty_firmware()
    code, out, err = run(capsys, "call", fw.path, "servo/2")
    assert code == 0, err
    assert json.loads(out) == {"servo": 2, "us": 1500} and fw.lines == ["SERVO,2"]


def test_call_errors(capsys):
    code, _, err = run(capsys, "call", "sim", "MOVE,0,0,0,0,100,99")
    assert code == 2 and "out_of_range" in err
    code, _, err = run(capsys, "call", "http://127.0.0.1:9", "STATUS", "--timeout", "0.5")
    assert code == 1 and "LinkError" in err


def test_calibrate_sonar_on_the_simulated_crawler(capsys, tmp_path):
    cal = tmp_path / "cal.json"
    cal.write_text(calibration.DEFAULT_CALIBRATION.read_text())
    csv_path = tmp_path / "readings.csv"
    # the ideal world: its noise is the calibration's model, so the fit must find it again
    code, out, err = run(capsys, "calibrate", "sonar", "--target", "sim", "--ideal", "--seed", "3", "--yes",
                         "--calibration",
                         str(cal), "--distances", "0.1,0.3,0.5,0.7,0.9,1.2,1.5", "--repeats", "30",
                         "--save-csv", str(csv_path))
    assert code == 0, err
    fitted = calibration.load_calibration(cal).sonar_noise
    truth = calibration.load_calibration().sonar_noise
    assert fitted.k == pytest.approx(truth.k, rel=0.25) and fitted.sigma0 == pytest.approx(truth.sigma0, abs=0.002)
    # the same readings fitted again from the file give the same model
    code, out, err = run(capsys, "calibrate", "sonar", "--from-csv", str(csv_path), "--calibration", str(cal))
    assert code == 0, err
    again = calibration.load_calibration(cal).sonar_noise
    assert (again.sigma0, again.k) == pytest.approx((fitted.sigma0, fitted.k))


def test_calibrate_gait_in_the_physical_world_recovers_the_surfaces_bias(capsys, tmp_path):
    """The physical world's walk differs from the kinematics by the surface's systematic error (walking.py);
    `crawler calibrate gait` walked there measures it, so the filter can use it."""
    from isas_crawler.sim import SimCrawler, default_scene_path, load_scene
    cal = tmp_path / "cal.json"
    cal.write_text(calibration.DEFAULT_CALIBRATION.read_text())
    code, out, err = run(capsys, "calibrate", "gait", "--target", "sim", "--seed", "2", "--profile",
                         "forward,turn_left", "--repeats", "150", "--calibration", str(cal))
    assert code == 0, err
    bias = SimCrawler(load_scene(default_scene_path()), seed=2).gait_bias
    fitted = calibration.load_calibration(cal).profiles
    for name, nominal in (("forward", (0.03, 0.0, 0.0)), ("turn_left", (0.0, 0.0, 0.3))):
        want = bias.apply(nominal)  # the kinematics' step as the surface makes it
        prof = fitted[name]
        sd = np.sqrt(np.diag(prof.cov))
        assert np.all(np.abs(np.array(prof.mean) - want) <= 4 * sd / np.sqrt(150) + [0.001, 0.001, 0.002]), \
            (name, prof.mean, want)
    assert abs(fitted["forward"].mean[2]) > 0.002  # the bias is there to be found: a 3 cm step turns 0.3°


def test_calibrate_gait_on_the_simulated_crawler(capsys, tmp_path):
    cal = tmp_path / "cal.json"
    start = json.loads(calibration.DEFAULT_CALIBRATION.read_text())
    start["profiles"]["forward"]["mean"] = [0.05, 0.0, 0.0]  # a wrong value the procedure must correct
    start["profiles"]["forward"]["cov"] = [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-3]]
    cal.write_text(json.dumps(start))
    meas = tmp_path / "steps.csv"
    code, out, err = run(capsys, "calibrate", "gait", "--target", "sim", "--ideal", "--seed", "2", "--profile",
                         "forward", "--repeats", "200", "--calibration", str(cal), "--save-measurements", str(meas))
    assert code == 0, err
    # the simulated crawler's step is the kinematic model of the MOVE plus the covariance it was given
    fwd = calibration.load_calibration(cal).profiles["forward"]
    sd = np.sqrt(np.diag(start["profiles"]["forward"]["cov"]))
    assert np.all(np.abs(np.array(fwd.mean) - [0.03, 0.0, 0.0]) <= 4 * sd / np.sqrt(200))
    assert np.diag(fwd.cov) == pytest.approx(np.diag(start["profiles"]["forward"]["cov"]), rel=0.3)
    code, _, err = run(capsys, "calibrate", "gait", "--measurements", str(meas), "--dry-run", "--calibration", str(cal))
    assert code == 0
    meas.write_text("profile,dx_m,dy_m,dtheta_rad\nforward,0.03,0,0\n")
    code, _, err = run(capsys, "calibrate", "gait", "--measurements", str(meas), "--calibration", str(cal))
    assert code == 2 and "need 3" in err
    meas.write_text("profile,dx\nforward,1\n")
    code, _, err = run(capsys, "calibrate", "gait", "--measurements", str(meas), "--calibration", str(cal))
    assert code == 2 and "missing column" in err


def test_plugins_register_and_only_their_own_absence_is_tolerated(tmp_path, monkeypatch, capsys):
    pkg = tmp_path / "plugins"
    for name, body in (("goodplug", "def register(sub):\n    p = sub.add_parser('hello')\n"
                                    "    p.set_defaults(func=lambda a: print('hi') or 0)\n"),
                       ("brokenplug", "import a_module_that_is_not_there\n")):
        (pkg / name).mkdir(parents=True)
        (pkg / name / "__init__.py").write_text("")
        (pkg / name / "cli.py").write_text(body)
    monkeypatch.setattr(isas_crawler, "__path__", [*isas_crawler.__path__, str(pkg)])
    monkeypatch.setattr(cli, "PLUGINS", ("goodplug", "notinstalled"))
    code, out, _ = run(capsys, "hello")
    assert code == 0 and out == "hi\n"
    monkeypatch.setattr(cli, "PLUGINS", ("brokenplug",))
    with pytest.raises(ModuleNotFoundError, match="a_module_that_is_not_there"):
        cli.main(["--help"])
    for mod in [m for m in sys.modules if m.startswith(("isas_crawler.goodplug", "isas_crawler.brokenplug"))]:
        del sys.modules[mod]  # only this test's plugins (a library's own plugin modules stay imported)


def test_calibrate_gait_with_an_operator_over_rest(capsys, yun, tmp_path, monkeypatch):
    import io
    y = yun()
    cal = tmp_path / "cal.json"
    cal.write_text(calibration.DEFAULT_CALIBRATION.read_text())
    # the operator types each step's measured displacement (cm, cm, degrees); a typo is asked again
    monkeypatch.setattr(sys, "stdin", io.StringIO("3.0 0.1 1\noops\n2.8 -0.1 -1\n3.2 0 0\n"))
    code, out, err = run(capsys, "calibrate", "gait", "--target", y.url, "--profile", "forward", "--repeats", "3",
                         "--calibration", str(cal))
    assert code == 0, err
    assert "three numbers, please" in out and y.lines.count("move/-60/0/0/0/100/1\r\n") == 3
    fwd = calibration.load_calibration(cal).profiles["forward"]
    assert fwd.mean == pytest.approx([0.03, 0.0, 0.0], abs=1e-9)
    assert fwd.cov[0][0] == pytest.approx(np.var([0.03, 0.028, 0.032], ddof=1))


def test_calibrate_gyro_on_the_simulated_crawler(capsys, tmp_path):
    """`crawler calibrate gyro` turns the simulated robot of --seed in place and writes the scale it fitted; the
    recorded series fit again from their CSV; bad input is a usage error."""
    from isas_crawler.physics import Gyro, GyroErrors
    cal = tmp_path / "cal.json"
    cal.write_text(calibration.DEFAULT_CALIBRATION.read_text())
    meas = tmp_path / "series.csv"
    code, out, err = run(capsys, "calibrate", "gyro", "--target", "sim", "--seed", "13", "--turns", "1",
                         "--series", "2", "--calibration", str(cal), "--save-measurements", str(meas))
    assert code == 0, err
    assert "2 series of 1 whole turns" in out and "gyro scale error" in out
    g = calibration.load_calibration(cal).gyro
    assert g.calibrated and abs(g.scale - Gyro(GyroErrors(), 13, session=1).scale) < 4 * g.scale_sigma
    code, out, err = run(capsys, "calibrate", "gyro", "--measurements", str(meas), "--dry-run",
                         "--calibration", str(cal))
    assert code == 0 and "dry run" in out
    meas.write_text("profile,moves\nturn_left,3\n")
    code, _, err = run(capsys, "calibrate", "gyro", "--measurements", str(meas), "--calibration", str(cal))
    assert code == 2 and "missing column" in err
    code, _, err = run(capsys, "calibrate", "gyro", "--calibration", str(cal))
    assert code == 2 and "give --target" in err
