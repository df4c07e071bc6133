"""The `crawler` command. This module holds `call`, `status` and `calibrate`; the subpackages in PLUGINS add theirs
through `register(subparsers)` in their cli modules (each subcommand sets func(args) -> exit code).

Exit codes: 0 success, 1 the crawler or the link failed, 2 bad usage or input.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys

from . import __version__
from .errors import ArgumentError, CrawlerError

PLUGINS = ("slam", "twin", "runs", "gui", "deploy", "track", "formats", "datasets")
PASSWORD_ENV = "ISAS_REST_PASSWORD"
TARGET_HELP = ("http://HOST[:PORT] (REST), serial:///dev/ttyACM0 or a device path, 'twin-url' (a running twin at "
               "$ISAS_TWIN_URL), or 'sim' / sim://SCENE.json (the simulated crawler)")


def _connect(args, **kw):
    from .robot import Crawler
    target = args.target
    if target == "sim" or target.startswith("sim://"):
        from .physics import physics_from_options
        kw["seed"] = getattr(args, "seed", None)
        kw["physics"] = physics_from_options(getattr(args, "ideal", False), getattr(args, "physics_off", None))
        return Crawler.connect(target, timeout=args.timeout, **kw)
    return Crawler.connect(target, password=args.password, timeout=args.timeout, **kw)


def _add_target(p, positional=True):
    if positional:
        p.add_argument("target", metavar="TARGET", help=TARGET_HELP)
    else:
        p.add_argument("--target", metavar="TARGET", help=TARGET_HELP)
    p.add_argument("--password", default=os.environ.get(PASSWORD_ENV),
                   help=f"REST password of user root (default ${PASSWORD_ENV}; none: open REST API)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds per reply (default 5)")
    p.add_argument("--seed", type=int, help="noise seed for the simulated crawler")
    add_physics_options(p, "the simulated crawler's")


class _PhysicsOff(argparse.Action):
    """--physics-off: stores its value; its help lists physics.EFFECTS, read only when the help is shown, since
    physics.py loads numpy and every `crawler …` builds the whole parser (docs/architecture.md, the import graph)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)

    @property
    def help(self):
        from .physics import EFFECTS
        return f"switch physical effects off one at a time: {', '.join(EFFECTS)}"

    @help.setter
    def help(self, _value):
        pass  # argparse.Action.__init__ assigns help=None; the text above is the help


def add_physics_options(p, whose="the"):
    """--ideal and --physics-off: the world a simulated crawler (or the twin) lives in (physics.py)."""
    p.add_argument("--ideal", action="store_true",
                   help=f"{whose} world without physics: the nearest wall in the cone plus Gaussian noise, the "
                        "profiles' Gaussian steps (default: the physical world, docs/slam.md)")
    p.add_argument("--physics-off", metavar="EFFECT[,EFFECT]", action=_PhysicsOff)


def _fail(msg, code=2) -> int:
    print(f"crawler: {msg}", file=sys.stderr)
    return code


def _crawler_error(e: CrawlerError) -> int:
    return _fail(f"{type(e).__name__}: {e}", 2 if isinstance(e, ArgumentError) else 1)


# ---- call, status ----------------------------------------------------------------------------------------

def cmd_call(args) -> int:
    try:
        with _connect(args, log=args.log) as c:
            reply = c.call(args.command)
    except CrawlerError as e:
        return _crawler_error(e)
    print(json.dumps(reply, separators=(",", ":")))
    return 0


def cmd_status(args) -> int:
    try:
        with _connect(args) as c:
            st = c.status()
    except CrawlerError as e:
        return _crawler_error(e)
    if args.json:
        print(json.dumps(st.raw, separators=(",", ":")))
        return 0
    link = st.link
    print(f"firmware {st.fw}, up {st.uptime:.1f} s, reset: {st.reset}, free RAM {st.ram_free} B, gait {st.gait}")
    print(f"servos {' '.join(f'{u} us' for u in st.servo_us)}; last error {st.err}")
    if link:
        print("link " + ", ".join(f"{k} {v}" for k, v in link.items()))
    return 0


# ---- calibrate -------------------------------------------------------------------------------------------

def _floats(text, what):
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{what}: comma-separated numbers expected, got {text!r}") from e
    if not vals or any(not math.isfinite(v) or v <= 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{what}: positive numbers expected, got {text!r}")
    return vals


def _distances(text):
    return _floats(text, "--distances")


def _readings_or_csv(text):
    """--readings N; a value that is no number is a CSV file, as `--readings CSV` meant until 0.1."""
    try:
        return int(text)
    except ValueError:
        return text


def _save(cal, args, what) -> int:
    from .calibration import calibration_path, save_calibration
    if args.dry_run:
        print(f"(dry run: {calibration_path(args.calibration)} not changed)")
        return 0
    path = save_calibration(cal, args.calibration)
    print(f"{what} written to {path}")
    return 0


def _fit_measurements(what, args, recorded, read_csv, measure, saved, write_csv, fit, usage):
    """The calibrate commands' one shape: the calibration file loaded; the measurements read from the CSV file
    `recorded`, or taken with --target (measure(cal), written to `saved` by write_csv when given), else `usage`;
    then fit(measurements). Returns (exit code, None) on a failure — the crawler's (1), bad input (2, as
    `calibrate WHAT: …`) — else (None, (cal, measurements, fitted))."""
    from .calibration import load_calibration
    try:
        cal = load_calibration(args.calibration)
        if recorded:
            measured = read_csv(recorded)
        elif args.target:
            measured = measure(cal)
            if saved:
                write_csv(measured, saved)
        else:
            return _fail(f"calibrate {what}: {usage}"), None
        return None, (cal, measured, fit(measured))
    except CrawlerError as e:
        return _crawler_error(e), None
    except (ValueError, OSError) as e:
        return _fail(f"calibrate {what}: {e}"), None


def _sim_wall_placer(crawler, sensor):
    """place(d) for a SimCrawler: a wall 1 m wide, d in front of the sensor, across its beam."""
    from .sim import Scene, beam_origin
    import numpy as np

    def place(d):
        origin, a = beam_origin(crawler.true_pose, crawler.calibration.beams[sensor])
        centre = origin + d * np.array([math.cos(a), math.sin(a)])
        across = 0.5 * np.array([-math.sin(a), math.cos(a)])
        crawler.set_scene(Scene(f"wall at {d} m", [np.array([centre - across, centre + across])]))
    return place


def _operator_placer(sensor, assume_yes):
    def place(d):
        msg = f"Put a flat target {d * 100:.0f} cm in front of sonar {sensor}, then press Enter: "
        if assume_yes:
            print(msg)
        else:
            input(msg)
    return place


def cmd_calibrate_sonar(args) -> int:
    from . import calibrate
    if isinstance(args.readings, str):  # `--readings CSV`, the option's meaning until 0.1 (CHANGELOG.md)
        args.from_csv, args.readings = args.readings, 10

    def measure(cal):
        with _connect(args, calibration=cal) as c:
            from .sim import SimCrawler
            place = (_sim_wall_placer(c, args.sensor) if isinstance(c, SimCrawler)
                     else _operator_placer(args.sensor, args.yes))
            distances = args.distances or list(calibrate.REPORT_DISTANCES)
            return calibrate.collect_sonar(c, distances, args.sensor, args.repeats, args.readings, place)

    def fit(readings):
        table = calibrate.sonar_table(readings, args.k)
        return table, calibrate.fit_sonar_noise(table)

    code, done = _fit_measurements("sonar", args, args.from_csv, calibrate.read_sonar_csv, measure, args.save_csv,
                                   calibrate.write_sonar_csv, fit,
                                   "give --target (take readings) or --from-csv CSV (fit recorded ones)")
    if done is None:
        return code
    cal, _, (table, noise) = done
    print(f"{'distance m':>10} {'n':>5} {'echo':>5} {'mean m':>8} {'std mm':>7} {'filtered m':>10} {'bias mm':>8}")
    for r in table:
        f = (lambda v, s=1.0, w=8, p=4: f"{v * s:>{w}.{p}f}" if v is not None else f"{'-':>{w}}")
        print(f"{r['distance']:>10.3f} {r['n']:>5} {r['echo']:>5} {f(r['mean'])} {f(r['std'], 1000, 7, 2)} "
              f"{f(r['filtered_mean'], 1, 10)} {f(r['bias'], 1000, 8, 2)}")
    print(f"noise model: sigma(r) = {noise.sigma0 * 1000:.2f} mm + {noise.k * 1000:.2f} mm/m * r")
    from .calibrate import with_sonar_noise
    return _save(with_sonar_noise(cal, noise), args, "sonar noise")


def _operator_meter():
    def measure():
        while True:
            text = input("measured step: dx_cm dy_cm dtheta_deg (body frame at the step's start): ")
            try:
                dx, dy, dth = (float(v) for v in text.split())
                return [dx / 100, dy / 100, math.radians(dth)]
            except ValueError:
                print("three numbers, please (e.g. 3.1 -0.2 1.5)")
    return measure


def cmd_calibrate_gait(args) -> int:
    from . import calibrate
    from .calibration import PROFILE_NAMES
    names = args.profile.split(",") if args.profile else list(PROFILE_NAMES)
    unknown = [n for n in names if n not in PROFILE_NAMES]
    if args.target and not args.measurements and unknown:
        return _fail(f"calibrate gait: unknown profile(s) {', '.join(unknown)}")

    def measure(cal):
        with _connect(args, calibration=cal) as c:
            from .sim import SimCrawler
            measured = {}
            for name in names:
                meter = calibrate.sim_step_meter(c) if isinstance(c, SimCrawler) else _operator_meter()
                print(f"{name}: {args.repeats} steps")
                measured[name] = calibrate.collect_gait(c, name, args.repeats, meter)
            return measured

    code, done = _fit_measurements("gait", args, args.measurements, calibrate.read_gait_csv, measure,
                                   args.save_measurements, calibrate.write_gait_csv, calibrate.fit_gait,
                                   "give --target (walk and measure) or --measurements CSV")
    if done is None:
        return code
    cal, measured, fitted = done
    for name, (mean, cov) in fitted.items():
        sd = [math.sqrt(max(cov[i][i], 0.0)) for i in range(3)]
        print(f"{name:>10}: mean dx {mean[0] * 100:+.2f} cm, dy {mean[1] * 100:+.2f} cm, "
              f"dθ {math.degrees(mean[2]):+.2f}°; sd {sd[0] * 100:.2f} cm, {sd[1] * 100:.2f} cm, "
              f"{math.degrees(sd[2]):.2f}°  (n={len(measured[name])})")
    return _save(calibrate.with_gait(cal, fitted), args, "gait profiles")


class _OperatorHeading:
    """The gyro calibration's reader for a real crawler: the operator aligns it and reads a protractor."""

    def __init__(self, assume_yes=False):
        self.assume_yes = assume_yes

    def start(self):
        msg = "Set the crawler's straight edge against the reference edge, then press Enter: "
        print(msg) if self.assume_yes else input(msg)

    def read(self):
        while True:
            text = input("angle of the crawler's edge past the reference edge, degrees counter-clockwise "
                         "(negative if short of it): ")
            try:
                return math.radians(float(text))
            except ValueError:
                print("one number, please (e.g. -2.5)")


def cmd_calibrate_gyro(args) -> int:
    from . import calibrate

    def measure(cal):
        turns = calibrate.GYRO_TURNS if args.turns is None else args.turns
        n = calibrate.GYRO_SERIES if args.series is None else args.series
        # the simulated robot of --seed on a session of its own (physics.Gyro): a calibration is not the run
        sim = args.target == "sim" or args.target.startswith("sim://")
        with _connect(args, calibration=cal, **({"gyro_session": 1} if sim else {})) as c:
            reader = calibrate.HeadingReader(lambda: c.true_pose, args.seed) if sim else _OperatorHeading()
            print(f"gyro: {n} series of {turns} whole turns in place, {', '.join(calibrate.GYRO_PROFILES)} "
                  "in turn")
            return calibrate.collect_gyro(c, reader, turns, n)

    code, done = _fit_measurements("gyro", args, args.measurements, calibrate.read_gyro_csv, measure,
                                   args.save_measurements, calibrate.write_gyro_csv, calibrate.fit_gyro,
                                   "give --target (turn and read) or --measurements CSV")
    if done is None:
        return code
    cal, series, fit = done
    for x in series:
        print(f"{x.profile:>10}: {x.moves} moves, gyro {math.degrees(x.gyro):+.2f}°, read {math.degrees(x.true):+.2f}°")
    print(f"gyro scale error {fit.scale * 100:+.3f} % ± {fit.scale_sigma * 100:.3f} %, zero rate left "
          f"{math.degrees(fit.rate):+.4f} ± {math.degrees(fit.rate_sigma):.4f} °/s (n={fit.series})")
    return _save(calibrate.with_gyro(cal, fit), args, "gyro scale")


# ---- the parser ------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crawler", description="Drive, simulate and map with the ISAS crawler.",
        epilog="Python: from isas_crawler import Crawler; c = Crawler.connect('http://arduino.local', "
               "password='arduino'); c.forward(); print(c.scan()). See docs/sdk.md.")
    parser.add_argument("--version", action="version", version=f"isas-crawler {__version__}")
    sub = parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")

    p = sub.add_parser("call", help="send one raw protocol command and print the reply",
                       description="Send one protocol command (e.g. US,0,10 or move/-60/0/0/0/100/1) and print the "
                                   "JSON reply. The line is checked as the firmware would before it is sent.")
    _add_target(p)
    p.add_argument("command", metavar="COMMAND", help="a protocol line, e.g. US,0,10 (docs/protocol.md)")
    p.add_argument("--log", metavar="FILE", help="append the exchange to this run log (JSON Lines)")
    p.set_defaults(func=cmd_call)

    p = sub.add_parser("status", help="print the crawler's STATUS", description="Print the firmware's STATUS.")
    _add_target(p)
    p.add_argument("--json", action="store_true", help="print the raw reply")
    p.set_defaults(func=cmd_status)

    cal = sub.add_parser("calibrate", help="calibration procedures (sonar noise, gait profiles, gyro scale)",
                         description="Fit the calibration file's sonar noise model, gait profiles or gyro scale.")
    csub = cal.add_subparsers(dest="what", metavar="sonar|gait|gyro", required=True)
    for name, func, doc in (
            ("sonar", cmd_calibrate_sonar, "Readings at known distances (the report: 20 x 10 readings at 2 cm to "
                                           "2 m) give mean and spread per distance and the noise model "
                                           "sigma(r) = sigma0 + k r."),
            ("gait", cmd_calibrate_gait, "Measured body-frame steps of each gait profile give its mean step and "
                                         "covariance."),
            ("gyro", cmd_calibrate_gyro, "Whole turns in place from a reference edge, the firmware's summed turns "
                                         "against the angle read at the end, give the gyro's scale error.")):
        p = csub.add_parser(name, help=doc.split(" give")[0].lower(), description=doc)
        _add_target(p, positional=False)
        p.add_argument("--calibration", metavar="FILE",
                       help="calibration file to update (default $ISAS_CALIBRATION or the package's)")
        p.add_argument("--dry-run", action="store_true", help="print the fit, change no file")
        if name != "gyro":
            p.add_argument("--repeats", type=int, default=20,
                           help="measurements per distance or profile (default 20)")
        p.set_defaults(func=func)
        if name == "sonar":
            p.add_argument("--from-csv", metavar="CSV", help="fit recorded readings (columns distance_m,reading_m)")
            p.add_argument("--save-csv", "--save-readings", metavar="CSV", help="also write the readings taken")
            p.add_argument("--sensor", type=int, default=0, choices=range(4), help="sonar 0-3 (default 0, front)")
            # default None: calibrate.REPORT_DISTANCES, taken when the command runs (calibrate.py loads numpy)
            p.add_argument("--distances", type=_distances, metavar="M,M,...",
                           help="known distances in metres (default the report's 0.02 ... 2.0)")
            p.add_argument("--readings", "--samples", type=_readings_or_csv, default=10, metavar="N",
                           help="readings per US request (default 10)")
            p.add_argument("--k", type=float, default=3.0, help="outlier rule for the filtered column (default 3)")
            p.add_argument("--yes", action="store_true", help="do not wait for Enter between distances")
        elif name == "gyro":
            # defaults: calibrate.GYRO_TURNS and GYRO_SERIES, filled in when the command runs (numpy loads late)
            p.add_argument("--turns", type=int, help="whole turns in place per series (default calibrate.GYRO_TURNS)")
            p.add_argument("--series", type=int,
                           help="series, turning left and right in turn (default calibrate.GYRO_SERIES)")
            p.add_argument("--measurements", metavar="CSV",
                           help="fit recorded series (columns profile,moves,seconds,gyro_rad,true_rad)")
            p.add_argument("--save-measurements", metavar="CSV", help="also write the series measured")
        else:
            p.add_argument("--measurements", metavar="CSV",
                           help="fit recorded steps (columns profile,dx_m,dy_m,dtheta_rad)")
            p.add_argument("--save-measurements", metavar="CSV", help="also write the steps measured")
            p.add_argument("--profile", metavar="NAME[,NAME]", help="profiles to walk (default all six)")

    for plugin in PLUGINS:
        module_name = f"{__package__}.{plugin}.cli"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name in (module_name, f"{__package__}.{plugin}"):
                continue  # that part is not installed
            raise
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
