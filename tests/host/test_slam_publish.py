"""The published map (slam.publish): rebuilt from the best path and every reading, conservatively."""
import math

import numpy as np
import pytest

from isas_crawler.slam.beams import beam_array
from isas_crawler.slam.experiment import interior, map_quality, rasterise, run_experiment
from isas_crawler.slam.grid import FREE, OCCUPIED, UNKNOWN, GridSpec
from isas_crawler.slam.publish import MapModel, rebuild_log_odds, rebuild_map
from isas_crawler.sim import scene_from_dict
from types import SimpleNamespace

BOX = scene_from_dict({"walls": [[[0, 0], [1.0, 0], [1.0, 0.8], [0, 0.8], [0, 0]]], "start": [0.5, 0.4, 0]})
GRID = GridSpec.from_extent(-0.3, -0.3, 1.3, 1.1, 0.02)
NOISE = SimpleNamespace(sigma0=0.003, k=0.003)


def _beams(cone_deg=30.0):
    """Four sonars 90° apart at the body's centre, as the crawler's."""
    return beam_array([SimpleNamespace(x=0.0, y=0.0, angle=a, cone=math.radians(cone_deg), max_range=4.0)
                       for a in (0.0, math.pi / 2, math.pi, -math.pi / 2)], NOISE)


def _box_range(x, y, th):
    """Range from (x, y) along th to the box's walls (the facing wall's direct echo)."""
    c, s = math.cos(th), math.sin(th)
    ts = [t for t in ((1.0 - x) / c if c > 1e-9 else math.inf, -x / c if c < -1e-9 else math.inf,
                      (0.8 - y) / s if s > 1e-9 else math.inf, -y / s if s < -1e-9 else math.inf)]
    return min(ts)


def _scans(path, beams):
    return [np.array([_box_range(p[0], p[1], p[2] + b[2]) for b in beams]) for p in path]


def _path():
    """The crawler turning on the spot in 3° steps at two places: every wall near a sonar's axis many times (a
    wall needs wall_l of evidence: some ten readings' arcs at half a metre)."""
    return np.array([[x, y, th] for x, y in ((0.5, 0.4), (0.35, 0.3)) for th in np.radians(np.arange(0.0, 90.0, 3.0))])


def test_direct_echoes_map_the_walls_and_carve_only_inside():
    b, path = _beams(), _path()
    ml = rebuild_map(GRID, path, _scans(path, b), b)
    truth = rasterise(BOX, GRID)
    q = map_quality(ml, truth, interior(truth, GRID, BOX.start))
    assert q["map_free_outside"] == 0 and q["map_strict_accuracy"] > 0.95
    assert q["map_wall_recall"] > 0.5 and (ml == FREE).sum() > 300
    r, c = GRID.world_to_cell(np.array([0.5, 1.0, 0.5]), np.array([0.4, 0.4, -0.2]))
    assert ml[r[0], c[0]] == FREE and ml[r[2], c[2]] == UNKNOWN
    assert (ml[r[1] - 1:r[1] + 2, c[1] - 1:c[1] + 2] == OCCUPIED).any()  # the right wall, within a cell


def test_a_reading_that_passes_a_found_wall_carves_to_it_and_marks_nothing_behind():
    b, path = _beams(), _path()
    scans = _scans(path, b)
    base = rebuild_log_odds(GRID, path, scans, b)
    # one more pose facing the right wall (0.5 m away) reads 0.75 m: a multipath echo from behind that wall
    long_path = np.vstack([path, [[0.5, 0.4, 0.0]]])
    long_scans = scans + [np.array([0.75, np.nan, np.nan, np.nan])]
    lo = rebuild_log_odds(GRID, long_path, long_scans, b)
    r, c = GRID.world_to_cell(np.array([1.1, 1.25, 0.7]), np.array([0.4, 0.4, 0.4]))
    assert lo[r[0], c[0]] == base[r[0], c[0]] == 0  # behind the wall: unknown, not carved
    assert lo[r[1], c[1]] == 0  # its band: no occupied evidence
    assert lo[r[2], c[2]] < base[r[2], c[2]] < 0  # inside the room: carved once more up to the wall


def test_a_reading_no_wall_explains_carves_only_the_unexplained_range():
    b = _beams()
    model = MapModel(unexplained_range=0.3)
    path = np.array([[0.5, 0.4, 0.0]])
    lo = rebuild_log_odds(GRID, path, [np.array([0.9, np.nan, np.nan, np.nan])], b, model)
    xs = GRID.x0 + (np.arange(GRID.width) + 0.5) * GRID.res
    r, _ = GRID.world_to_cell(np.array([0.5]), np.array([0.4]))
    carved = xs[lo[r[0]] < 0]
    assert carved.size and carved.max() < 0.5 + 0.3 and carved.min() >= 0.5
    assert not (lo > 0).any()  # one arc reaches no wall level


def test_no_echo_says_nothing_and_bad_input_is_refused():
    b = _beams()
    path = np.array([[0.5, 0.4, 0.0]])
    assert not rebuild_log_odds(GRID, path, [np.full(4, np.nan)], b).any()
    with pytest.raises(ValueError, match="one pose per scan"):
        rebuild_map(GRID, path, [np.full(4, np.nan)] * 2, b)
    for bad in ({"l_free": 0.1}, {"carve_cone": 0.0}, {"wall_l": 0.0}, {"rounds": 0}, {"unexplained_range": -1}):
        with pytest.raises(ValueError):
            MapModel(**bad)


def test_the_experiment_reports_the_published_map_beside_the_particles():
    r = run_experiment(particles=20, seed=2)
    m = r.metrics
    assert r.published_map is not None and r.published_map.shape == r.best_map.shape
    again = rebuild_map(r.grid, r.best_path, r.scans, r.slam.beams)
    np.testing.assert_array_equal(again, r.published_map)
    assert len(r.scans) == m["steps"] + 1
    for k in ("map_strict_accuracy", "map_cells_known", "map_free_outside", "map_wall_recall"):
        assert "published_" + k in m
    assert m["published_map_cells_known"] == int((r.published_map != UNKNOWN).sum())
