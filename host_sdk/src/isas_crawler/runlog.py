"""The run log: one JSON object per line, every command, reply, reading, motion and pose, with timestamps.

Record types (all carry "t", seconds since the epoch, and "type"):
    start    {"target", ...}                        what was driven (URL, "sim", scene, seed)
    command  {"line"}                               a protocol line as sent
    reply    {"line", "reply" | "error", "elapsed_s"} the decoded reply, or {"name", "code", "message"}
    reading  {"sensor", "raw", "kept", "mean", "std", "rule", "k", "value", "no_echo"}   metres
    scan     {"ranges"}                             the four estimates in sensor order (null = no echo)
    motion   {"name", "move", "done"}               a MOVE by profile name (null for a raw MOVE)
    pose     {"kind": "true" | "estimated", "pose": [x, y, θ]}
    note     {"text"}
"""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path

TYPES = ("start", "command", "reply", "reading", "scan", "motion", "pose", "note")


class RunLogError(ValueError):
    """A run log line that is not a record."""


class RunLog:
    """Append records to a JSON Lines file; flushed per record so a crash loses at most the last one."""

    def __init__(self, path, mode="w"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open(mode, encoding="utf-8")
        self._lock = threading.Lock()

    def write(self, type_: str, **fields) -> dict:
        if type_ not in TYPES:
            raise ValueError(f"run log record type must be one of {TYPES}, got {type_!r}")
        rec = {"t": time.time(), "type": type_, **fields}
        line = json.dumps(rec, separators=(",", ":"), allow_nan=False, default=_plain)
        with self._lock:
            self._f.write(line + "\n")
            self._f.flush()
        return rec

    def pose(self, pose, kind="true", **fields):
        return self.write("pose", kind=kind, pose=[float(v) for v in pose], **fields)

    def close(self):
        with self._lock:
            if not self._f.closed:
                self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _plain(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_runlog(path, types=None) -> list[dict]:
    """All records of a run log (optionally only the given types); raises RunLogError naming the bad line."""
    out = []
    with Path(path).open(encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                raise RunLogError(f"{path}:{n}: not JSON ({e.msg})") from e
            if not isinstance(rec, dict) or rec.get("type") not in TYPES or not isinstance(rec.get("t"), (int, float)):
                raise RunLogError(f"{path}:{n}: not a run log record (needs numeric 't' and a known 'type')")
            if types is None or rec["type"] in types:
                out.append(rec)
    return out


def steps(records) -> list[dict]:
    """Group a run's records into SLAM steps: the motions since the previous scan, then the scan.

    Returns [{"motion": name, "count": n, "motions": [[name, n], ...], "ranges": [4 values],
    "true_pose": [...] | None[, "ms": the MOVE replies' duration][, "imu": reply]}, ...]: "motion" and "count"
    are the last motion before the scan (n its profile steps done), "motions" all of them in order; a scan before
    any motion is a step with motion None (the initial scan); "imu", when the log has one, is the last IMU reply
    between the scan and the next motion (Controller(gyro=True) reads the gyro's turn there), "imus" all of them
    in order (the zero rate's reads at rest come first).
    """
    out, motions, true_pose, ms = [], [], None, 0
    for r in records:
        if r["type"] == "reply" and r.get("line") == "IMU" and isinstance(r.get("reply"), dict) and out \
                and not motions:
            out[-1]["imu"] = r["reply"]
            out[-1].setdefault("imus", []).append(r["reply"])
        elif r["type"] == "reply" and str(r.get("line", "")).startswith("MOVE") and isinstance(r.get("reply"), dict):
            ms += r["reply"].get("ms", 0) if isinstance(r["reply"].get("ms", 0), (int, float)) else 0
        elif r["type"] == "motion":
            motions.append([r.get("name"), int(r.get("steps", r.get("done", 1)))])
        elif r["type"] == "pose" and r.get("kind") == "true":
            true_pose = r["pose"]
        elif r["type"] == "scan":
            name, count = motions[-1] if motions else (None, 0)
            out.append({"motion": name, "count": count, "motions": motions, "ranges": r["ranges"],
                        "true_pose": true_pose, **({"ms": ms} if ms else {})})
            motions, ms = [], 0
    return out
