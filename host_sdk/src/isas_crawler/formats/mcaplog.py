"""A run as an MCAP file (run.mcap) that Foxglove plays back: the map growing, both routes, the particles, the sonar
and the protocol exchange, stamped in the run's time (the run log's clock, nanoseconds since the epoch).

Messages are JSON (message encoding "json") described by JSON Schemas (schema encoding "jsonschema"); byte fields
are base64 strings, as Foxglove reads JSON. Where one of Foxglove's well-known schemas fits, the channel uses its
name and fields, so Foxglove's 3D panel draws it without an extension:

| topic | schema | one message per | what |
|---|---|---|---|
| /map | foxglove.Grid | SLAM step | the best particle's map, frame "map": per cell red, green, blue, alpha (the map.pgm shade: occupied 0, free 254, never seen 205), occupancy (uint8, p in %), log_odds (int8, the filter's q) |
| /pose/estimate | foxglove.PoseInFrame | SLAM step | the best particle's pose |
| /pose/true | foxglove.PoseInFrame | SLAM step | the true pose (sim, twin; a robot's log has none) |
| /route/estimate, /route/true | foxglove.PosesInFrame | SLAM step | each route so far |
| /particles | foxglove.PointCloud | SLAM step | every particle: x, y, z, heading (rad), weight (float32) |
| /sonar | isas_crawler.Sonar | scan | per beam: the range (null: no echo), its readings, the rule that kept them, the mounting and the cone (frame "base_link") |
| /motion | isas_crawler.Motion | MOVE | the profile name, the MOVE's arguments, what the firmware did |
| /command, /reply | isas_crawler.Command, isas_crawler.Reply | line | every protocol line sent, and its decoded reply or error |

Step 0 is the initial scan, so a run of K motions has K + 1 messages on the per-step topics; each step's messages
carry the time of the run log's record of that step's estimate (its scan in a log without estimates).
The per-step topics come from `StepFrame`s that `FrameRecorder` takes after every step of a Controller; the others
from the run log's records, so `crawler log convert` makes the same file of an old log by replaying its SLAM.
"""
from __future__ import annotations

import base64
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..slam.grid import FREE, OCCUPIED, GridSpec, ml_map, q_to_probability
from .rosmap import PIXEL_FREE, PIXEL_OCCUPIED, PIXEL_UNKNOWN

MAP_FRAME, BODY_FRAME = "map", "base_link"
UINT8, INT8, FLOAT32 = 1, 2, 7  # foxglove.NumericType

# ---- the schemas (JSON Schema, the field names of Foxglove's well-known schemas) --------------------------

_NUM, _INT, _STR = {"type": "number"}, {"type": "integer"}, {"type": "string"}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_ANY = {}  # a decoded reply: any JSON value


def _obj(title, description, **props):
    return {"title": title, "description": description, "type": "object", "properties": props}


def _array(items):
    return {"type": "array", "items": items}


_TIME = _obj("time", "seconds and nanoseconds since the epoch", sec=_INT, nsec=_INT)
_VEC2 = _obj("foxglove.Vector2", "a 2-D vector", x=_NUM, y=_NUM)
_VEC3 = _obj("foxglove.Vector3", "a 3-D vector", x=_NUM, y=_NUM, z=_NUM)
_QUAT = _obj("foxglove.Quaternion", "a rotation", x=_NUM, y=_NUM, z=_NUM, w=_NUM)
_POSE = _obj("foxglove.Pose", "a position and orientation", position=_VEC3, orientation=_QUAT)
_FIELD = _obj("foxglove.PackedElementField", "one field of each packed element", name=_STR, offset=_INT,
              type=_INT)
_MOUNT = _obj("mount", "the beam's origin and direction in the body frame (m, rad CCW)", x=_NUM, y=_NUM, angle=_NUM)
_BEAM = _obj("beam", "one sonar's reading of a scan", sensor=_INT, range={"type": ["number", "null"]},
             no_echo=_ANY, readings=_ANY, kept=_ANY, mean=_ANY, std=_ANY, rule=_ANY, mount=_MOUNT, cone=_NUM,
             min_range=_NUM, max_range=_NUM)

SCHEMAS = {
    "foxglove.Grid": _obj("foxglove.Grid", "a 2-D grid of cells", timestamp=_TIME, frame_id=_STR, pose=_POSE,
                          column_count=_INT, cell_size=_VEC2, row_stride=_INT, cell_stride=_INT,
                          fields=_array(_FIELD), data=_BYTES),
    "foxglove.PoseInFrame": _obj("foxglove.PoseInFrame", "a pose in a frame", timestamp=_TIME, frame_id=_STR,
                                 pose=_POSE),
    "foxglove.PosesInFrame": _obj("foxglove.PosesInFrame", "poses in a frame", timestamp=_TIME, frame_id=_STR,
                                  poses=_array(_POSE)),
    "foxglove.PointCloud": _obj("foxglove.PointCloud", "packed points", timestamp=_TIME, frame_id=_STR, pose=_POSE,
                                point_stride=_INT, fields=_array(_FIELD), data=_BYTES),
    "isas_crawler.Sonar": _obj("isas_crawler.Sonar", "a scan of all sonars", timestamp=_TIME, frame_id=_STR,
                               beams=_array(_BEAM)),
    "isas_crawler.Motion": _obj("isas_crawler.Motion", "a MOVE by profile name", timestamp=_TIME,
                                name={"type": ["string", "null"]}, move=_ANY, done=_ANY),
    "isas_crawler.Command": _obj("isas_crawler.Command", "a protocol line as sent", timestamp=_TIME, line=_STR),
    "isas_crawler.Reply": _obj("isas_crawler.Reply", "the decoded reply to a line, or its error", timestamp=_TIME,
                               line=_STR, reply=_ANY, error=_ANY, elapsed_s=_ANY),
}

TOPICS = {  # topic: schema
    "/map": "foxglove.Grid",
    "/pose/estimate": "foxglove.PoseInFrame",
    "/pose/true": "foxglove.PoseInFrame",
    "/route/estimate": "foxglove.PosesInFrame",
    "/route/true": "foxglove.PosesInFrame",
    "/particles": "foxglove.PointCloud",
    "/sonar": "isas_crawler.Sonar",
    "/motion": "isas_crawler.Motion",
    "/command": "isas_crawler.Command",
    "/reply": "isas_crawler.Reply",
}
STEP_TOPICS = ("/map", "/pose/estimate", "/pose/true", "/route/estimate", "/route/true", "/particles")


# ---- what a run gives per step --------------------------------------------------------------------------

@dataclass
class StepFrame:
    """The filter after one step: its pose estimate (FastSLAM.estimate), the best particle's log-odds map, every
    particle, the true pose."""
    estimate: np.ndarray
    q: np.ndarray  # (H, W) int8 log-odds of the best particle
    particles: np.ndarray  # (N, 3)
    weights: np.ndarray  # (N,)
    true_pose: np.ndarray | None = None
    t: float = 0.0  # when it was taken (time.time(), the run log's clock)
    grid: GridSpec | None = None  # the map's grid then (a grid may grow during a run)


class FrameRecorder:
    """Controller observer: a StepFrame after every step (Controller.observers)."""

    def __init__(self):
        self.frames: list[StepFrame] = []
        self.grid: GridSpec | None = None

    def __call__(self, controller) -> None:
        slam = controller.slam
        self.grid = slam.grid
        truth = controller.true_route[-1] if len(controller.true_route) == len(controller.est_route) else None
        self.frames.append(StepFrame(np.array(slam.estimate, float), slam.best_log_odds().copy(),
                                     np.array(slam.poses, float), np.array(slam.weights, float),
                                     None if truth is None else np.array(truth, float), time.time(), slam.grid))


# ---- messages -------------------------------------------------------------------------------------------

def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(p) -> dict:
    x, y, th = (float(v) for v in p[:3])
    return {"position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(th / 2), "w": math.cos(th / 2)}}


def yaw_of(pose_msg: dict) -> float:
    """The heading of a foxglove.Pose about z (the inverse of the writer's quaternion)."""
    o = pose_msg["orientation"]
    return 2.0 * math.atan2(o["z"], o["w"])


def grid_message(ns: int, q: np.ndarray, grid: GridSpec) -> dict:
    """foxglove.Grid of a log-odds map: red, green, blue, alpha, occupancy (%), log_odds per cell, row 0 at the
    grid's corner (x0, y0)."""
    q = np.asarray(q, np.int8)
    ml = ml_map(q)
    shade = np.full(q.shape, PIXEL_UNKNOWN, np.uint8)
    shade[ml == FREE] = PIXEL_FREE
    shade[ml == OCCUPIED] = PIXEL_OCCUPIED
    occupancy = np.rint(100 * q_to_probability()[q.astype(np.int16) + 128]).astype(np.uint8)
    cells = np.stack([shade, shade, shade, np.full(q.shape, 255, np.uint8), occupancy, q.view(np.uint8)], axis=-1)
    names = ("red", "green", "blue", "alpha", "occupancy")
    fields = [{"name": n, "offset": i, "type": UINT8} for i, n in enumerate(names)]
    fields.append({"name": "log_odds", "offset": 5, "type": INT8})
    return {"timestamp": _stamp(ns), "frame_id": MAP_FRAME, "pose": _pose((grid.x0, grid.y0, 0.0)),
            "column_count": int(grid.width), "cell_size": {"x": float(grid.res), "y": float(grid.res)},
            "row_stride": int(grid.width) * 6, "cell_stride": 6, "fields": fields,
            "data": base64.b64encode(cells.tobytes()).decode("ascii")}


def grid_cells(msg: dict) -> dict:
    """The fields of a /map message as (H, W) arrays (the reader's side of grid_message)."""
    raw = np.frombuffer(base64.b64decode(msg["data"]), np.uint8)
    w, stride = msg["column_count"], msg["cell_stride"]
    cells = raw.reshape(-1, w, stride)
    return {f["name"]: cells[..., f["offset"]].view(np.int8 if f["type"] == INT8 else np.uint8)
            for f in msg["fields"]}


def particles_message(ns: int, poses: np.ndarray, weights: np.ndarray) -> dict:
    pts = np.zeros((len(poses), 5), np.float32)
    pts[:, 0], pts[:, 1], pts[:, 3], pts[:, 4] = poses[:, 0], poses[:, 1], poses[:, 2], weights
    fields = [{"name": n, "offset": 4 * i, "type": FLOAT32} for i, n in enumerate(("x", "y", "z", "heading",
                                                                                  "weight"))]
    return {"timestamp": _stamp(ns), "frame_id": MAP_FRAME, "pose": _pose((0.0, 0.0, 0.0)), "point_stride": 20,
            "fields": fields, "data": base64.b64encode(pts.astype("<f4").tobytes()).decode("ascii")}


def _step_times(records, frames) -> list[int]:
    """The time of each step: the run log's estimated-pose records, else its scans (a log without a filter), else
    when the frames were taken (a run whose log holds neither, e.g. the GUI's replay)."""
    n = len(frames)
    est = [r["t"] for r in records if r["type"] == "pose" and r.get("kind") == "estimated"]
    scans = [r["t"] for r in records if r["type"] == "scan"]
    times = est if len(est) >= n else scans if len(scans) >= n else [f.t for f in frames]
    return [_ns(t) for t in times[:n]]


def _sonar_message(ns, scan, readings, beams) -> dict:
    out = []
    for i, value in enumerate(scan.get("ranges") or []):
        r = readings.get(i, {})
        b = beams[i] if i < len(beams) else None
        beam = {"sensor": i, "range": value, "no_echo": r.get("no_echo", value is None),
                "readings": r.get("raw"), "kept": r.get("kept"), "mean": r.get("mean"), "std": r.get("std"),
                "rule": r.get("rule")}
        if b is not None:
            beam.update(mount={"x": b.x, "y": b.y, "angle": b.angle}, cone=b.cone, min_range=b.min_range,
                        max_range=b.max_range)
        out.append(beam)
    return {"timestamp": _stamp(ns), "frame_id": BODY_FRAME, "beams": out}


def run_messages(records, frames, grid: GridSpec | None, beams=()) -> list[tuple[int, str, dict]]:
    """(log time ns, topic, message) of a run, in time order: the per-step topics from `frames` (each on its own
    grid, else `grid`), the others from the run log's `records`."""
    msgs = []
    times = _step_times(records, frames)
    est_route, true_route = [], []
    for ns, f in zip(times, frames):
        stamp = _stamp(ns)
        msgs.append((ns, "/map", grid_message(ns, f.q, f.grid or grid)))
        msgs.append((ns, "/pose/estimate", {"timestamp": stamp, "frame_id": MAP_FRAME, "pose": _pose(f.estimate)}))
        est_route.append(_pose(f.estimate))
        msgs.append((ns, "/route/estimate", {"timestamp": stamp, "frame_id": MAP_FRAME, "poses": list(est_route)}))
        if f.true_pose is not None:
            msgs.append((ns, "/pose/true", {"timestamp": stamp, "frame_id": MAP_FRAME, "pose": _pose(f.true_pose)}))
            true_route.append(_pose(f.true_pose))
            msgs.append((ns, "/route/true", {"timestamp": stamp, "frame_id": MAP_FRAME, "poses": list(true_route)}))
        msgs.append((ns, "/particles", particles_message(ns, f.particles, f.weights)))
    readings = {}
    for r in records:
        ns = _ns(r["t"])
        kind = r["type"]
        if kind == "command":
            msgs.append((ns, "/command", {"timestamp": _stamp(ns), "line": r.get("line", "")}))
        elif kind == "reply":
            msgs.append((ns, "/reply", {"timestamp": _stamp(ns), "line": r.get("line", ""), "reply": r.get("reply"),
                                        "error": r.get("error"), "elapsed_s": r.get("elapsed_s")}))
        elif kind == "motion":
            msgs.append((ns, "/motion", {"timestamp": _stamp(ns), "name": r.get("name"), "move": r.get("move"),
                                         "done": r.get("done")}))
        elif kind == "reading" and isinstance(r.get("sensor"), int):
            readings[r["sensor"]] = r
        elif kind == "scan":
            msgs.append((ns, "/sonar", _sonar_message(ns, r, readings, list(beams))))
            readings = {}
    msgs.sort(key=lambda m: m[0])  # stable: a step's messages keep their order
    return msgs


def write_mcap(path, records, frames, grid: GridSpec | None, beams=(), metadata: dict | None = None) -> Path:
    """run.mcap of a run (zstd-compressed chunks, with the summary and indexes Foxglove seeks by). Written beside
    and then renamed, so a failure leaves no half file."""
    from mcap.writer import CompressionType, Writer
    from .. import __version__
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    msgs = run_messages(records, frames, grid, beams)
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"isas_crawler {__version__}")
        schema_ids = {name: w.register_schema(name, "jsonschema", json.dumps(s).encode()) for name, s in
                      SCHEMAS.items()}
        used = {topic for _, topic, _ in msgs}
        channels = {t: w.register_channel(t, "json", schema_ids[s]) for t, s in TOPICS.items() if t in used}
        seq = dict.fromkeys(channels, 0)
        for ns, topic, m in msgs:
            w.add_message(channels[topic], log_time=ns, publish_time=ns, sequence=seq[topic],
                          data=json.dumps(m, separators=(",", ":"), allow_nan=False).encode())
            seq[topic] += 1
        if metadata:
            w.add_metadata("isas_crawler.run", {str(k): json.dumps(v) if not isinstance(v, str) else v
                                                for k, v in metadata.items()})
        w.finish()
    tmp.replace(p)
    return p


def read_mcap(path, topics=None) -> dict[str, list[tuple[int, dict]]]:
    """{topic: [(log time ns, decoded message), ...]} of an MCAP file of JSON messages."""
    from mcap.reader import make_reader
    out: dict[str, list] = {}
    with Path(path).open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=topics, log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return out


def summary(path) -> dict:
    """What an MCAP file holds: {topic: (schema, message count)}, the time span, the metadata."""
    from mcap.reader import make_reader
    with Path(path).open("rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    if s is None:
        raise ValueError(f"{path}: an MCAP file without a summary section")
    counts = s.statistics.channel_message_counts if s.statistics else {}
    topics = {c.topic: (s.schemas[c.schema_id].name if c.schema_id in s.schemas else "", counts.get(cid, 0))
              for cid, c in s.channels.items()}
    st = s.statistics
    return {"topics": topics, "start_ns": st.message_start_time if st else None,
            "end_ns": st.message_end_time if st else None, "metadata": meta}


def show_step(msgs: dict, out, step: int | None = None) -> int:
    """Draw what a run.mcap holds at one step (read_mcap's dict): the /map grid, both routes up to it and the
    particles, with the figures' own map view (isas_crawler.plots); writes the PNG `out` and returns the step drawn."""
    from types import SimpleNamespace

    from matplotlib.figure import Figure

    from ..plots import MapView
    maps = msgs.get("/map") or []
    if not maps:
        raise ValueError("the file holds no /map messages")
    k = len(maps) - 1 if step is None else int(step)
    if not 0 <= k < len(maps):
        raise IndexError(f"step {k} is not in the file (steps 0 to {len(maps) - 1})")
    grid = maps[k][1]
    q = grid_cells(grid)["log_odds"]
    x0, y0 = grid["pose"]["position"]["x"], grid["pose"]["position"]["y"]
    h, w = q.shape
    res = grid["cell_size"]["x"]

    def route(topic):
        items = msgs.get(topic) or []
        if not items:
            return None
        poses = items[min(k, len(items) - 1)][1]["poses"]
        return np.array([[p["position"]["x"], p["position"]["y"], yaw_of(p)] for p in poses]).reshape(-1, 3)

    parts = msgs.get("/particles") or []
    pts = np.zeros((0, 3))
    if parts:
        raw = np.frombuffer(base64.b64decode(parts[min(k, len(parts) - 1)][1]["data"]), "<f4").reshape(-1, 5)
        pts = raw[:, [0, 1, 3]].astype(float)
    est = route("/route/estimate")
    snap = SimpleNamespace(ml_map=ml_map(q), extent=(x0, x0 + w * res, y0, y0 + h * res), particles=pts,
                           est_route=est if est is not None else np.zeros((1, 3)), true_route=route("/route/true"),
                           walls=[])
    fig = Figure(figsize=(7.6, 5.2), dpi=110)
    MapView(fig.add_subplot(), title=f"run.mcap, step {k}: /map, /route/true (red), /route/estimate (blue), "
                                     "/particles", legend_outside=True).update(snap)
    fig.tight_layout()
    fig.savefig(out)
    return k
