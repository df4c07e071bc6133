"""The run log: JSON Lines records written while driving, read back and grouped into steps."""
import json

import pytest

from isas_crawler import runlog


def test_write_read_and_steps(tmp_path):
    p = tmp_path / "sub" / "run.jsonl"
    with runlog.RunLog(p) as log:
        log.write("start", target="sim")
        log.write("scan", ranges=[0.5, None, 0.2, 1.0])
        log.write("motion", name="forward", move=[-60, 0, 0, 0, 100, 1], done=1, steps=1)
        log.pose([0.1, 0.2, 0.3], kind="true")
        log.pose([0.1, 0.2, 0.31], kind="estimated")
        log.write("scan", ranges=[0.4, None, 0.3, 1.0])
        log.write("motion", name="turn_left", move=[0, -60, 60, 0, 100, 2], done=2, steps=2)
        log.write("motion", name="forward", move=[-60, 0, 0, 0, 100, 1], done=1, steps=1)
        log.write("scan", ranges=[0.3, None, 0.3, 1.0])
        with pytest.raises(ValueError):
            log.write("bogus")
    recs = runlog.read_runlog(p)
    assert [r["type"] for r in recs] == ["start", "scan", "motion", "pose", "pose", "scan", "motion", "motion", "scan"]
    assert all(isinstance(r["t"], float) for r in recs)
    assert runlog.steps(recs) == [
        {"motion": None, "count": 0, "motions": [], "ranges": [0.5, None, 0.2, 1.0], "true_pose": None},
        {"motion": "forward", "count": 1, "motions": [["forward", 1]], "ranges": [0.4, None, 0.3, 1.0],
         "true_pose": [0.1, 0.2, 0.3]},
        {"motion": "forward", "count": 1, "motions": [["turn_left", 2], ["forward", 1]],
         "ranges": [0.3, None, 0.3, 1.0], "true_pose": [0.1, 0.2, 0.3]}]
    assert len(runlog.read_runlog(p, types={"pose"})) == 2


def test_bad_lines_are_named(tmp_path):
    p = tmp_path / "bad.jsonl"
    p.write_text(json.dumps({"t": 1.0, "type": "note", "text": "ok"}) + "\n\n{oops\n")
    with pytest.raises(runlog.RunLogError, match=r"bad.jsonl:3: not JSON"):
        runlog.read_runlog(p)
    p.write_text(json.dumps({"type": "note"}) + "\n")
    with pytest.raises(runlog.RunLogError, match=":1: not a run log record"):
        runlog.read_runlog(p)
