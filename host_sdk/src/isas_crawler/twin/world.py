"""World coupling: a scene and the crawler's true pose, tied to the rig.

Motion comes from what the pins did (architecture.md): the servo pulses the rig decoded are turned into frames
(t, [us0..us3]) and fed to the SDK's gait kinematics (kinematics.gait_increments); each frame's body step moves the
true pose, plus seeded random-walk noise drawn per frame, so a seed gives the same path however the polls fell.
Whenever the pose changes, the four ranges for it (the SDK's cone casting, sim.cast_cone) go to the rig. Pulses
flagged unpowered (fault servo_unpowered) move no leg. The physical world (physics.Physics, the default; see
World) instead queues each ping's echo in the rig from the HC-SR04 acoustics and walks with SimCrawler's walking
errors: the surface's bias frame by frame, and the random part of walking.Walker.movement for each of a motion's
movements, as SimCrawler draws it: drawn when the MOVE line passes the REST front (plan_move; the commanded trace
gives its nominal step), so the gyro plays its heading error spread over the motion's frames, as a real gyro sees
it, and applied to the pose once the motion ends (the servos at rest), walls stopping the body. A motion whose line
the world did not see (another port, a SERVO command) gets its errors drawn at its end, and the gyro plays their
rotation there, in one burst.
The IMU sees what a level body would: gravity on +z, and on the gyro's z axis the body's rotation. The world
knows a rotation only once it has consumed the frames that made it, a poll after the fact, so it hands each poll's
rotation to the rig as a segment of z rate (rig `gyro GZ US`) that lasts as long as those frames did and whose
rate times duration is that rotation (through the gyro's scale error, rounding carried over to the next segment;
in the ideal world plus a random walk of noise, GYRO_NOISE): the rig queues them (`gyro GZ US queue`), each
playing from the end of the one before (or from its arrival, in simulated time), so the z rate follows the body's
rate a poll late with no overlap (twice the rate) or hole between polls, and the firmware's sum over a MOVE and
its settling sees the whole turn, a poll late. (Played from their arrival and added up where they overlapped, the
polls' jitter made the rate a comb of 0, 56 and 112 °/s steps in a turn; the firmware's 10 ms samples, stretched
to 13-24 ms while it answered a command, then missed or doubled part of a step: 0.2-0.7° of a turn.) The world polls every POLL_SIM_S of simulated time
(poll_period), so the lag stays under the firmware's 300 ms of settling however fast the twin runs.
The part's own errors on the z rate, its zero-rate offset (walking on with simulated time) and its white noise
per sample, are the physical world's gyro (physics.Gyro, SimCrawler's too): the world hands offset and noise to
the rig (`gyro_errors`), which adds them to every sample of the z rate as the firmware reads it.
The body is a disc (sim.BODY_RADIUS): a wall stops its translation at contact, as in SimCrawler (one rule, in
sim.move_with_contact); `contacts` counts the body steps a wall stopped.
"""

import logging
import math
import threading
import time

import numpy as np

from .. import kinematics, limits, motion_model
from ..calibration import default_calibration

log = logging.getLogger("isas_crawler.twin.world")

POLL_S = 0.05
# The gyro's segments play a poll late, and the firmware sums the rate for 300 ms past a gait (IMU_YAW_SETTLE_MS):
# the last segment must be pushed and played by then, so a twin faster than real time polls more often in wall time.
POLL_SIM_S = 0.05       # simulated seconds between two polls
POLL_MIN_S = 0.005      # wall seconds: the fastest the world polls (and a free-running rig's period)
# A segment lasts as long as its frames did, but ends at most GYRO_LAG_S of simulated time after its last frame: a
# poll that came late (a busy host) plays its rotation faster, down to GYRO_SEGMENT_MIN_S (two of the firmware's
# 10 ms samples), instead of letting it run past the firmware's 300 ms of settling after a gait; and frames after a
# gap in the pulses (a reset, a halted CPU), which span the gap, do not play out over seconds of later time.
GYRO_LAG_S = 0.15
# The world's lease on the rig's time (rig `lease`): simulated time runs at most this far past the world's last
# poll, so a poll can come at most this late however busy the host is (the core waits for it): the servos' rest
# (MOTION_REST_S) is seen, the motion's walking errors drawn and their rotation played (GYRO_LAG_S) inside the
# firmware's 300 ms of settling. Without it a loaded host (load 9 on 2 cores) lost 0.5-2.7° of a turn from the
# firmware's sum on a quarter of the demo's motions.
LEASE_S = 0.08
GYRO_SEGMENT_MIN_S = 2 * limits.IMU_YAW_PERIOD_MS / 1000
# A MOVE's walking errors drawn at its line (World.plan_move) are the next motion's if it starts within this long
# (simulated time) of the line: a line the firmware refused moves no servo, and its plan must not go to a later one.
# (The first MOVE after a twin's start was seen to move its servos 2.5 s after its line.)
PLAN_WAIT_S = 10.0
# A servo does not follow pulse changes inside its dead band (hobby servos: 1-8 µs); the firmware's edges jitter by
# ±1 µs, which must not walk the crawler.
SERVO_DEADBAND_US = 2
# Random-walk motion noise: variance grows with the distance walked and the angle turned, so it does not depend
# on how often the trace is polled. sigma_xy = sqrt(k_trans·|step|), sigma_θ = sqrt(k_rot·|dθ|).
DEFAULT_MOTION_NOISE = (1e-4, 2e-3)       # (m, rad): 3 mm over a 9 cm step, 1.4° over a 0.3 rad turn
# MPU-6050 at its reset full scales (±2 g, ±250 °/s); temperature register = (°C − 36.53) · 340.
IMU_LSB_PER_G = 16384
IMU_LSB_PER_DPS = 131.0
IMU_TEMP_C = 25.0
# The ideal world's gyro noise (no gyro physics) as a random walk of the summed rate: the SDK's spread of a
# movement's measured turn (motion_model.GYRO_TURN_SIGMA, an assumed figure) over a gait of about 4 s; drawn from
# a stream of its own. Played per poll, a single read at rest sees about 1 °/s of it (GYRO_NOISE / √(poll / 2)),
# far above the part's 0.08 °/s: the physical world has the part's own noise per sample instead (physics.Gyro).
GYRO_NOISE = motion_model.GYRO_TURN_SIGMA / math.sqrt(4.0)  # rad/√s
# The part's zero-rate offset goes to the rig again once it has wandered this far (1/1000 LSB)
GYRO_ZRO_STEP_MLSB = 10


def poll_period(speed) -> float:
    """Wall seconds between polls for a rig at `speed` (simulated/wall; 0 = free-running): POLL_SIM_S of its time."""
    return max(POLL_MIN_S, POLL_SIM_S / speed) if speed and speed > 0 else POLL_MIN_S


def gyro_duration(span_s, lag_s=0.0) -> float:
    """Seconds to play a segment of frames that lasted span_s and ended lag_s ago: as long as they lasted, but short
    enough to end within GYRO_LAG_S of their end, and not under GYRO_SEGMENT_MIN_S."""
    return max(GYRO_SEGMENT_MIN_S, min(span_s, GYRO_LAG_S - lag_s))


def gyro_segment(turn, span_s, residual=0.0):
    """(raw z rate, duration µs, residual) of a segment whose rate times duration is `turn` rad over span_s.

    The raw rate is rounded to whole LSB (131 per °/s); what the rounding leaves out is returned as `residual`
    (LSB·s) to carry into the next segment, so a sum of segments stays exact. A rate beyond the part's ±250 °/s
    saturates, and the excess is lost, as it is on the part."""
    us = max(1, int(round(span_s * 1e6)))
    want = math.degrees(turn) * IMU_LSB_PER_DPS + residual  # LSB·s
    rounded = int(round(want / (us * 1e-6)))
    return max(-32768, min(32767, rounded)), us, want - rounded * us * 1e-6


def mlsb(rate) -> int:
    """A z rate (rad/s) in 1/1000 of the raw register's LSB (rig `gyro_errors`)."""
    return int(round(math.degrees(rate) * IMU_LSB_PER_DPS * 1000))


def imu_raw(yaw_rate=0.0, temp_c=IMU_TEMP_C):
    """Raw registers (ax, ay, az, gx, gy, gz, temp) of a level, resting body turning at yaw_rate (rad/s, CCW)."""
    gz = max(-32768, min(32767, round(math.degrees(yaw_rate) * IMU_LSB_PER_DPS)))
    return (0, 0, IMU_LSB_PER_G, 0, 0, int(gz), int(round((temp_c - 36.53) * 340)))


# The servos are at rest (a motion has ended) once no pulse has changed for this long: three servo frames. Within a
# gait a frame changes every 20 ms (a step whose servos are there takes no time), a ramp's last µs may hide in the
# dead band for one frame; a poll that finds no new frame at all (a busy host) says nothing.
MOTION_REST_S = 0.06
PROFILE_RAD_M = 0.1  # m per rad: how a motion's heading change weighs against its translation (nearest_profile)


def step_path(step) -> float:
    """How far a nominal body step (dx, dy, dθ) walks, with headings weighed PROFILE_RAD_M metres per rad."""
    return abs(float(step[0])) + abs(float(step[1])) + PROFILE_RAD_M * abs(float(step[2]))


def nearest_profile(calibration, nominal):
    """(profile, n): the calibration's motion profile nearest a motion's nominal body step, and how many of its
    movements the motion is (a MOVE with count n; 0: less than half of one, not a gait, e.g. the start-up's
    servos going to their centres or a SERVO command, which SimCrawler moves without walking errors too),
    judged with headings weighed PROFILE_RAD_M metres per rad."""
    w = np.array([1.0, 1.0, PROFILE_RAD_M])
    v = np.asarray(nominal, dtype=float) * w
    best = None
    for profile in calibration.profiles.values():
        m = np.asarray(profile.mean, dtype=float) * w
        n = max(0, int(round(float(v @ m) / float(m @ m)))) if float(m @ m) > 0 else 0
        miss = float(np.linalg.norm(v / max(n, 1) - m))
        if best is None or miss < best[0]:
            best = (miss, profile, n)
    return best[1], best[2]


class FrameBuilder:
    """Servo frames (t_s, [us0..us3]) from decoded pulses: a frame closes when a servo pulses again (the firmware
    refreshes all four every SERVO_FRAME_US). State carries over between calls, so a frame split across two polls
    is not lost. Unpowered pulses (fault servo_unpowered) leave that servo where it was, and so do changes within
    the servo's dead band."""

    def __init__(self, deadband_us=SERVO_DEADBAND_US):
        self.deadband_us = deadband_us
        self.widths = [None] * 4
        self._pending = set()
        self._frame_t = 0.0

    def add(self, pulses):
        frames = []
        for pulse in sorted(pulses, key=lambda p: p.t_us):
            if not 0 <= pulse.servo < 4:
                continue
            if pulse.servo in self._pending:
                if None not in self.widths:
                    frames.append((self._frame_t, list(self.widths)))
                self._pending.clear()
            if not self._pending:
                self._frame_t = pulse.t_us * 1e-6
            self._pending.add(pulse.servo)
            held = self.widths[pulse.servo]
            if pulse.powered and (held is None or abs(pulse.width_us - held) > self.deadband_us):
                self.widths[pulse.servo] = pulse.width_us   # NOTE: an unpowered servo holds where it was
        return frames


PINGS_QUEUED = 10  # pings per sensor the physical world queues in the rig for a pose (the SDK's scan: 10)


class World:
    """Scene + true pose; `step()` consumes new servo pulses, `start()` does so every POLL_S in a thread.

    physics (physics.Physics; None: everything on): the physical world of SimCrawler. Its gyro: the part's offset,
    its wander over simulated time, scale error and white noise per sample (physics.Gyro; the rig draws the
    noise, `gyro_errors`); gyro_noise (default: GYRO_NOISE with no gyro physics, else 0) adds the ideal world's
    random walk. Its sonar: for every pose
    the body rests at, the world draws PINGS_QUEUED pings per sensor from the HC-SR04 acoustics
    (physics.WorldSonar, sensors 0-3 in turn, as a scan asks for them) and queues them in the rig (`echoes`, one
    per ping: noise, ghosts, crosstalk and dropouts included; rig.md), the static range (the first echo) behind
    them. Its walk: each frame's body step goes through the surface's bias (walking.GaitBias), and when a motion
    ends (end_motion: a poll or a command finds the servos at rest) its random errors are drawn as SimCrawler
    draws them, per movement (walking.Walker.movement: heavy-tailed noise shaped by the nearest calibration
    profile's covariance, slips), motion_noise (0, 0) turning them off. Physics.ideal(): the cone cast and the
    Gaussian random walk of before (motion_noise, frame by frame).
    """

    def __init__(self, scene, rig, seed=0, calibration=None, motion_noise=DEFAULT_MOTION_NOISE, poll_s=POLL_S,
                 body_radius=None, gyro_noise=None, physics=None):
        from .. import sim       # NOTE: late, so the bridge daemon's process never loads the SDK's sim
        from ..physics import Gyro, Physics, WorldSonar, make_walker
        self._sim = sim
        self.physics = Physics() if physics is None else physics
        self.sonar = WorldSonar(scene, self.physics.sonar, seed) if self.physics.sonar is not None else None
        self.walker = make_walker(scene, self.physics.walking, seed) if self.physics.walking is not None else None
        self.gyro = Gyro(self.physics.gyro, seed)  # the run's gyro offset (ZRO) and scale (physics.py)
        self._queued_pose = None               # the pose whose pings the rig holds
        self.scene = scene
        self._segments = scene.segments
        self.body_radius = sim.BODY_RADIUS if body_radius is None else float(body_radius)
        self.contacts = 0
        self.rig = rig
        self.calibration = calibration or default_calibration()
        self.rng = np.random.default_rng(seed)
        self.motion_noise = tuple(float(v) for v in motion_noise)
        self.poll_s = poll_s
        start = getattr(scene, "start", None)
        self._pose = np.array(start if start is not None else (0.0, 0.0, 0.0), dtype=float)
        self.route = [tuple(self._pose)]       # true pose after every change
        self.lost_pulses = False
        self._since_us = None
        self._builder = FrameBuilder()
        self._last_frame = None
        self._motion = None                    # the motion walking now (physical world): its start pose, nominal
        self.motions = 0                       # motions ended (the physical world's errors drawn for each)
        self._imu = None                       # raw IMU values last given to the rig
        self.imu_held = False                  # True while values set by hold_imu() stand
        if gyro_noise is None:
            gyro_noise = GYRO_NOISE if self.physics.gyro is None else 0.0
        self.gyro_noise = float(gyro_noise)    # rad/√s: the ideal world's random walk of the summed rate
        self._gyro_errors = None               # (zro, sigma) mLSB last given to the rig
        self._gyro_seeded = False
        self._gyro_now_us = None               # simulated time the gyro's offset has walked to
        self._gyro_rng = np.random.default_rng([int(seed), motion_model.GYRO_STREAM] if seed is not None else None)
        self._gyro_residual = 0.0              # LSB·s left over by the segments' rounding
        self._gyro_until_s = 0.0               # simulated time the rig's queued segments play until
        self.turned = 0.0                      # rad: the true rotation of the last consume()
        self.gyro_turn = 0.0                   # rad: the rotation the gyro plays for it (a plan's share included)
        self._plan = None                      # the next MOVE's walking errors, drawn at its line (plan_move)
        self._motion_plan = None               # the plan of the motion walking now
        self._unplayed = 0.0                   # rad: the heading error of the motion that ended, not yet played
        self.turn_span_s = 0.0                 # its frames' simulated duration
        self.turn_end_s = 0.0                  # the simulated time of its last frame
        self._lock = threading.RLock()
        self._step_lock = threading.Lock()     # step() runs from the world's thread and from the REST front
        self._stop = threading.Event()
        self._thread = None
        self.errors = []
        self.servos_moved = False              # whether the last consume() saw a servo change its pulse
        self.servos_resting = True             # whether no pulse has changed for MOTION_REST_S of frames
        self._change_t = -math.inf             # the time of the last frame that changed a pulse

    # --- pose and ranges
    @property
    def true_pose(self):
        with self._lock:
            return tuple(float(v) for v in self._pose)

    def set_pose(self, pose):
        """Place the crawler (x, y, θ) and give the rig the ranges for it."""
        with self._lock:
            self._pose = np.array(pose, dtype=float)
            self.route.append(self.true_pose)
        self.push_ranges()

    def ranges(self):
        """True ranges (m, None beyond range) of the four sonars at the true pose, in sensor order: the cone cast
        (ideal world), or the first echo the acoustics hear (physical world)."""
        pose = self.true_pose
        if self.sonar is not None:
            return [self.sonar.echoes(np.array(pose), beam).first()[0] for beam in self.calibration.beams]
        return [self._sim.cast_cone(self.scene, pose, beam) for beam in self.calibration.beams]

    def push_ranges(self):
        mm = [None if r is None or not math.isfinite(r) else r * 1000.0 for r in self.ranges()]
        self.rig.set_ranges(mm)
        if self.sonar is not None:
            self.queue_pings()
        return mm

    def ping_readings(self, pose=None, n=PINGS_QUEUED):
        """n pings per sensor (metres as the firmware reports them, None: no echo) drawn from the world's sonar at
        `pose` (default the true pose), sensors in turn: what SimCrawler's scan() draws at that pose and seed."""
        pose = np.array(self.true_pose if pose is None else pose, dtype=float)
        return [self.sonar.readings(pose, beam, s, n) for s, beam in enumerate(self.calibration.beams)]

    def queue_pings(self):
        """Draw the pings of the true pose and queue them in the rig, once per pose (the physical world)."""
        pose = self.true_pose
        if pose == self._queued_pose:
            return None
        self._queued_pose = pose
        pings = self.ping_readings(pose)
        self.rig.clear_echoes()
        for s, rs in enumerate(pings):
            # the rig times a path in its air at config.h's speed of sound, as the firmware turns it back
            self.rig.queue_echoes(s, [None if r is None else r * 1000.0 for r in rs])
        return pings

    # --- motion from servo pulses
    def consume(self, pulses):
        """Move the true pose by decoded pulses (in any order, later than those before); the body step."""
        self.turned, self.turn_span_s, self.gyro_turn = 0.0, 0.0, 0.0
        self.servos_moved = False
        frames = self._builder.add(pulses)
        if self._last_frame is not None:
            frames.insert(0, self._last_frame)
        if not frames:
            return (0.0, 0.0, 0.0)
        self._last_frame = frames[-1]
        if len(frames) < 2:
            return (0.0, 0.0, 0.0)
        first_change = None
        for a, b in zip(frames, frames[1:]):
            if b[1] != a[1]:
                self.servos_moved, self._change_t = True, b[0]
                first_change = a[0] if first_change is None else first_change
        self.servos_resting = frames[-1][0] - self._change_t >= MOTION_REST_S - 1e-9
        steps = kinematics.gait_increments(frames, self.calibration)
        dx, dy, dth = kinematics.compose_steps(steps)
        span_s = frames[-1][0] - frames[0][0]
        self.turn_span_s, self.turn_end_s = span_s, frames[-1][0]
        if len(steps) == 0:
            return (0.0, 0.0, 0.0)
        k_trans, k_rot = self.motion_noise
        with self._lock:
            if self.walker is not None and self._motion is None and self.servos_moved:
                self._motion = (self._pose.copy(), np.zeros(3))
                self._attach_plan(first_change)
            for step in steps:  # frame by frame: the same draws however the polls batched the frames
                if self.walker is not None:  # the physical world: the surface's bias per frame; the rest at the end
                    noisy = self.walker.bias.apply(step)
                    if self._motion is not None:
                        self._motion[1][:] += step
                else:
                    dist = math.hypot(step[0], step[1])
                    noisy = step + self.rng.standard_normal(3) * np.array(
                        [math.sqrt(k_trans * dist), math.sqrt(k_trans * dist), math.sqrt(k_rot * abs(step[2]))])
                self._pose, hit = self._sim.move_with_contact(self._segments, self._pose, noisy, self.body_radius)
                self.contacts += hit
                self.turned += float(noisy[2])  # a wall stops the translation only: the body turns in full
            self.route.append(self.true_pose)
            self.gyro_turn = self.turned + self._plan_share(steps)
        return (dx, dy, dth)

    # --- a MOVE's walking errors, drawn at its line (physical world)
    def plan_move(self, line):
        """Draw the walking errors of the MOVE in `line` (a request line on its way to the sketch) now, before the
        servos move: its nominal step from the commanded trace (gait.commanded_trace from the servos' pulses now)
        and its path, so that the gyro can play the errors' rotation as the body walks (_plan_share)
        while the pose takes them at its end (end_motion), as SimCrawler's walk does. None: not a MOVE, the
        ideal world, or the servos not at rest."""
        if self.walker is None or self.motion_noise == (0.0, 0.0):
            return None
        from ..gait import commanded_trace
        from ..protocol import parse_line
        try:
            cmd = parse_line(line)
        except Exception:  # NOTE: the firmware answers a bad line; the world has nothing to plan
            return None
        if cmd is None or cmd.word != "MOVE":
            return None
        with self._lock:
            if self._motion is not None or not self.servos_resting or None in self._builder.widths:
                return None
            frames = commanded_trace(cmd.args, list(self._builder.widths), self.calibration)
            steps = kinematics.gait_increments(frames, self.calibration)
            nominal = np.array(kinematics.compose_steps(steps))
            drawn = self._draw_errors(nominal)
            if drawn is None:
                return None
            path = sum(step_path(step) for step in steps)
            self._plan = dict(error=drawn[0], n=drawn[1], path=path, walked=0.0, played=0.0,
                              made_s=self._gyro_now_us * 1e-6 if self._gyro_now_us else 0.0)
            return self._plan

    def _attach_plan(self, t0):
        """A motion starts at frame time t0: the plan of the MOVE line before it (within PLAN_WAIT_S) is its."""
        plan, self._plan = self._plan, None
        fresh = plan is not None and t0 is not None and t0 - plan["made_s"] <= PLAN_WAIT_S
        self._motion_plan = plan if fresh else None

    def _plan_share(self, steps):
        """The rotation (rad) of the walking motion's planned heading error the gyro plays with its nominal body
        steps `steps` (kinematics.gait_increments of a poll's frames): the error in proportion to the path walked
        (step_path) against the commanded trace's, so it grows as the body walks, and is whole at the trace's end."""
        plan = self._motion_plan
        if self._motion is None or plan is None:
            return 0.0
        plan["walked"] += sum(step_path(step) for step in steps)
        frac = 1.0 if plan["path"] <= 0 else min(1.0, plan["walked"] / plan["path"])
        share = float(plan["error"][2]) * (frac - plan["played"])
        plan["played"] = frac
        return share

    def _draw_errors(self, nominal):
        """(error, n) of a motion of nominal step `nominal` (body frame of its start): walking.Walker.movement's
        random part for each of its n movements, heavy-tailed noise shaped by the covariance of the calibration
        profile nearest it, and slips; None for less than half a movement (not a gait)."""
        profile, n = nearest_profile(self.calibration, nominal)
        if n == 0:
            return None
        cov = motion_model.cov_sqrt(profile.cov)
        each = nominal / n
        biased = self.walker.bias.apply(each)
        error = np.zeros(3)
        for _ in range(n):
            error += self.walker.movement(each, cov) - biased
        return error, n

    def end_motion(self):
        """The physical world's walking errors of the motion that just ended (the servos came to rest): the
        random part of walking.Walker.movement, drawn once per movement as SimCrawler draws it — heavy-tailed
        noise shaped by the covariance of the calibration profile nearest the motion's nominal step, and slips —
        and applied at its end, in the frame of the pose it started from, walls stopping the body. A motion of
        several movements (MOVE with count n) gets n draws, n from its nominal step against the profile's."""
        if self._motion is None:
            return None
        start, nominal = self._motion
        self._motion = None
        plan, self._motion_plan = self._motion_plan, None
        self._unplayed = 0.0
        played = 0.0 if plan is None else float(plan["error"][2]) * plan["played"]
        if self.motion_noise == (0.0, 0.0) or not np.any(nominal):
            self.gyro_turn -= played
            return None
        _, n = nearest_profile(self.calibration, nominal)
        if plan is not None and plan["n"] == n:
            error = plan["error"]                # drawn at the MOVE line; the gyro has played `played` of it
        else:                                    # no line seen, or the motion was not the MOVE's (a STOP)
            self.gyro_turn -= played
            played = 0.0
            drawn = self._draw_errors(nominal)
            if drawn is None:
                return None
            error = drawn[0]
        c, s_ = math.cos(start[2]), math.sin(start[2])
        world = np.array([c * error[0] - s_ * error[1], s_ * error[0] + c * error[1]])
        cc, sc = math.cos(self._pose[2]), math.sin(self._pose[2])
        body = np.array([cc * world[0] + sc * world[1], -sc * world[0] + cc * world[1], error[2]])
        with self._lock:
            self._pose, hit = self._sim.move_with_contact(self._segments, self._pose, body, self.body_radius)
            self.contacts += hit
            self.turned += float(error[2])
            self._unplayed = float(error[2]) - played
            self.gyro_turn += self._unplayed       # what the gyro has not played of it yet
            self.route.append(self.true_pose)
        self.motions += 1
        return error

    def before_command(self, line=None):
        """Run by the REST front before a request line goes to the sketch: the world brought up to date (step),
        then a MOVE's walking errors drawn (plan_move)."""
        moved = self.step()
        if line is not None:
            try:
                self.plan_move(line)
            except Exception as exc:  # NOTE: the request still goes through; the motion's end draws instead
                log.warning("plan_move failed: %r", exc)
        return moved

    def step(self, poll=False):
        """Read the pulses since the last call from the rig, move by them, push the new ranges; the body step.
        Called every poll_s by the world's thread (poll=True), and by the REST front before each command reaches
        the sketch (Twin), so a scan after a MOVE sees the pose the MOVE ended at, not one a poll behind. The
        physical world queues a pose's pings when the body is at rest in a poll, or before a command."""
        with self._step_lock:
            return self._step(poll)

    def _step(self, poll=False):
        trace = self.rig.servo_trace(self._since_us)
        if trace.lost and self._since_us is not None:
            self.lost_pulses = True
            log.warning("servo trace lost pulses; the true pose misses part of a motion")
        if trace.pulses:
            self._since_us = trace.next_us
        elif self._since_us is None:
            self._since_us = trace.now_us
        moved = self.consume(trace.pulses)
        if self.walker is not None and self._motion is not None and self.servos_resting:
            error = self.end_motion()            # the servos came to rest: the motion's random errors
            if error is not None:
                moved = tuple(float(v) for v in error)
                # a whole movement's heading error (a slip: several degrees) played over one poll's frames would
                # clip at the part's ±250 °/s: what is left of it plays as long as the lag allows, inside the
                # settling (all of it when the world did not see the MOVE's line)
                if self._unplayed != 0.0:
                    self.turn_span_s = max(self.turn_span_s, GYRO_LAG_S)
        if self.sonar is None:
            if moved != (0.0, 0.0, 0.0):
                self.push_ranges()
        elif not poll or moved == (0.0, 0.0, 0.0):  # while walking, a poll's pings would never be heard
            if self.true_pose != self._queued_pose:
                self.push_ranges()
        with self._lock:                       # hold_imu() must not be overwritten between check and push
            if self._gyro_now_us is not None and trace.now_us > self._gyro_now_us:
                self.gyro.advance((trace.now_us - self._gyro_now_us) * 1e-6)  # the offset wanders with time
            self._gyro_now_us = trace.now_us
            if not self.imu_held:  # while held, the body's rotation is not the gyro's: nothing is pushed
                self.push_imu()
                if self.turn_span_s > 0 and (self.gyro_turn != 0.0 or self.gyro_noise > 0):
                    # at rest too: the gyro's noise never rests
                    self.push_gyro(self.gyro_turn, self.turn_span_s, trace.now_us * 1e-6 - self.turn_end_s,
                                   trace.now_us * 1e-6)
        return moved

    def push_gyro(self, turn, span_s, lag_s=0.0, now_s=None):
        """Give the rig a z-rate segment whose sum is the rotation `turn` (rad) of frames that lasted span_s and
        ended lag_s ago, through the run's gyro scale error (physics.Gyro), plus the ideal world's random walk
        over span_s (gyro_noise; gyro_duration says how long it plays). The part's offset and noise are the rig's
        (push_imu, `gyro_errors`), added to every sample, so the firmware sums them over the gait and its settling
        as it would on the part."""
        measured = (turn * (1.0 + self.gyro.scale)
                    + self.gyro_noise * math.sqrt(span_s) * float(self._gyro_rng.standard_normal()))
        # queued: it starts when the segment before ends, so its lag counts from then
        queued_s = max(0.0, self._gyro_until_s - now_s) if now_s is not None else 0.0
        gz, us, self._gyro_residual = gyro_segment(measured, gyro_duration(span_s, lag_s + queued_s),
                                                   self._gyro_residual)
        reply = self.rig.push_gyro(gz, us, queue=True)
        self._gyro_until_s = int(reply.get("until_us", 0)) * 1e-6
        return gz, us

    def push_imu(self, force=False):
        """Give the rig the IMU registers of the body at rest, when they differ from what the rig has (its z rate
        comes from the gyro segments), and the gyro's own errors (push_gyro_errors)."""
        raw = imu_raw()
        if force or raw != self._imu:
            self.rig.set_imu(*raw)
            self._imu = raw
        self.push_gyro_errors(force)
        return raw

    def push_gyro_errors(self, force=False, off=False):
        """Give the rig the part's zero-rate offset and white noise per sample (physics.Gyro; rig `gyro_errors`),
        once it has wandered GYRO_ZRO_STEP_MLSB from what the rig has; the noise's seed the first time. off: none
        (values held by hand). The ideal world's gyro has neither."""
        want = (0, 0) if off else (mlsb(self.gyro.offset), mlsb(self.gyro.sample_sigma))
        have = self._gyro_errors
        if (not force and have is not None and want[1] == have[1]
                and abs(want[0] - have[0]) < (GYRO_ZRO_STEP_MLSB if want[0] else 1)):
            return have
        if self.physics.gyro is None and have is None and want == (0, 0):
            self._gyro_errors = want        # the rig's reset state: nothing to say
            return want
        seed = () if self._gyro_seeded else (self.gyro.noise_seed,)
        self.rig.gyro_errors(*want, *seed)
        self._gyro_seeded = True
        self._gyro_errors = want
        return want

    def hold_imu(self, ax, ay, az, gx, gy, gz, temp):
        """Set raw IMU registers by hand and keep them (the body's motion no longer updates them; the gyro segments
        still playing are dropped, so the held z rate is what the part shows)."""
        with self._lock:
            self.imu_held = True
            self.rig.clear_gyro()
            self._gyro_until_s = 0.0
            self.push_gyro_errors(off=True)
            self.rig.set_imu(ax, ay, az, gx, gy, gz, temp)
            self._imu = (ax, ay, az, gx, gy, gz, temp)

    def release_imu(self):
        """Back to the IMU values of the body's state."""
        with self._lock:
            self.imu_held = False
            self.push_imu(force=True)

    # --- thread
    def start(self):
        self.push_ranges()
        self.push_imu()
        self.rig.lease(int(LEASE_S * 1e6))  # from now on the core waits for the world's polls (LEASE_S)
        self._thread = threading.Thread(target=self._run, name="twin-world", daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.wait(self.poll_s):
            if not self.rig.running:
                self.errors.append("rig not running; world stopped")
                log.warning("rig not running; the world stops following it")
                break
            try:
                self.step(poll=True)
            except Exception as exc:             # NOTE: keep the world alive; a test reads `errors`
                if self._stop.is_set():
                    break
                self.errors.append(repr(exc))
                log.warning("world step failed: %r", exc)
                del self.errors[:-100]

    def stop(self, timeout=2.0):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            try:
                if self.rig.running:
                    self.rig.lease(0)  # no world polls any more: the rig's time must not wait for them
            except Exception as exc:  # a rig on its way down: nothing to release
                log.debug("lease not released: %r", exc)

    def wait_rest(self, timeout=10.0):
        """Wait until the world has seen the servos at rest (MOTION_REST_S of unchanged frames, simulated time)
        and applied the ended motion's walking errors; returns the true pose. After a MOVE's reply this is the
        pose the scan is taken at, whatever the host's load (wait_idle's quiet time is wall time)."""
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                done = self.servos_resting and self._motion is None
            if done:
                return self.true_pose
            if time.monotonic() >= deadline:
                raise TimeoutError(f"the servos still moving after {timeout} s")
            time.sleep(self.poll_s)

    def wait_idle(self, quiet_s=0.3, timeout=10.0):
        """Poll until the pose has not changed for quiet_s (a motion's last pulses are consumed)."""
        deadline = time.monotonic() + timeout
        last, since = self.true_pose, time.monotonic()
        while time.monotonic() < deadline:
            time.sleep(self.poll_s)
            pose = self.true_pose
            if pose != last:
                last, since = pose, time.monotonic()
            elif time.monotonic() - since >= quiet_s:
                return pose
        raise TimeoutError(f"true pose still changing after {timeout} s")
