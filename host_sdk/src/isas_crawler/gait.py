"""The firmware's gait sequence (docs/protocol.md "The gait") as commanded servo traces.

The simulated crawler moves by feeding these traces to models.gait_displacement, as the twin does with the
pulses it measured; a gait bug in either place shows up as wrong motion.
"""
from __future__ import annotations

from .models import SERVO_BACK, SERVO_BIG, SERVO_FRONT, SERVO_HEIGHT, Calibration, default_calibration

# One movement: each entry is {servo: position %}; servos of one entry ramp together.
NORMALISE = ({SERVO_HEIGHT: 0.0}, {SERVO_FRONT: 50.0, SERVO_BACK: 50.0}, {SERVO_HEIGHT: 100.0},
             {SERVO_BIG: 50.0}, {SERVO_HEIGHT: 0.0})


def movement_steps(b, f, k, lo, hi) -> list[dict[int, float]]:
    """The servo targets of one movement of MOVE,b,f,k,lo,hi: normalise, then the four gait steps."""
    return [*NORMALISE, {SERVO_HEIGHT: float(lo)}, {SERVO_BIG: 50.0 + b / 2.0}, {SERVO_HEIGHT: float(hi)},
            {SERVO_FRONT: 50.0 + f / 2.0, SERVO_BACK: 50.0 + k / 2.0}]


def rest_us(calibration: Calibration | None = None) -> list[int]:
    """Pulses after the firmware's start-up: every servo at its trimmed centre (50 %)."""
    cal = calibration or default_calibration()
    return [s.centre_us for s in cal.servos]


def commanded_trace(move, start_us=None, calibration: Calibration | None = None, t0=0.0):
    """Frames (t_s, [us0..us3]) of MOVE args (b, f, k, lo, hi, n), one per servo frame, ramped at the
    firmware's SERVO_MAX_SPEED_US_PER_FRAME; the first frame is the start state at t0. calibration: anything with
    .servos and .timing (a Calibration)."""
    cal = calibration or default_calibration()
    b, f, k, lo, hi, n = move
    speed = cal.timing.max_speed_us_per_frame
    us = list(start_us) if start_us is not None else rest_us(cal)
    t = t0
    frames = [(t, list(us))]
    for _ in range(int(n)):
        for step in movement_steps(b, f, k, lo, hi):
            target = {i: cal.servos[i].to_us(p) for i, p in step.items()}
            while any(us[i] != u for i, u in target.items()):
                for i, u in target.items():
                    us[i] += max(-speed, min(speed, u - us[i]))
                t += cal.timing.frame_s
                frames.append((t, list(us)))
    return frames
