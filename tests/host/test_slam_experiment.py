"""The simulated experiment (SimCrawler + FastSLAM) and the benchmark command, end to end but small."""
import json
import math

import numpy as np
import pytest

from isas_crawler.slam.experiment import MAP_MARGIN, make_filter, map_quality, rasterise, run_experiment


def test_experiment_on_the_default_scene_and_route():
    r = run_experiment(particles=100, seed=4)
    m = r.metrics
    for key in ("particles", "steps", "final_error_m", "max_error_m", "mean_error_m", "seed"):
        assert key in m
    assert m["particles"] == 100 and m["seed"] == 4 and m["steps"] == len(r.motions) > 50
    assert r.true_poses.shape == r.est_poses.shape == (m["steps"] + 1, 3)
    np.testing.assert_allclose(r.errors, np.hypot(*(r.est_poses[:, :2] - r.true_poses[:, :2]).T))
    assert m["max_error_m"] == r.errors.max() and m["final_error_m"] == r.errors[-1]
    odo = run_experiment(particles=1, seed=4).metrics
    assert m["max_error_m"] < 0.12 and m["mean_error_m"] < odo["mean_error_m"]
    assert m["map_accuracy"] > 0.85 and m["map_wall_recall"] > 0.3
    json.dumps(m)  # metrics.json must serialise


def test_make_filter_covers_walls_and_start_and_averages_the_noise():
    from isas_crawler.models import default_calibration
    cal = default_calibration()
    walls = [[[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]]]
    f = make_filter(3, cal, start=(1.4, 0.2, 0.1), walls=walls, seed=2, samples=4)
    g = f.grid
    assert g.x0 == -MAP_MARGIN and g.y0 == -MAP_MARGIN
    assert g.x0 + g.width * g.res >= 1.4 + MAP_MARGIN - 1e-9 and g.y0 + g.height * g.res >= 0.5 + MAP_MARGIN - 1e-9
    assert f.beams[0, 6] == cal.sonar_noise.sigma0 / 2 and f.n == 3 and np.allclose(f.poses, [1.4, 0.2, 0.1])
    free = make_filter(2, cal, start=(0.0, 0.0, 0.0), size=2.0)  # no walls: a square around the start
    assert free.grid.width * free.grid.res == 2.0 and free.grid.x0 == -1.0


def test_unknown_start_heading_and_heuristic_run():
    r = run_experiment(particles=100, seed=1, unknown_heading=math.radians(10), likelihood="heuristic",
                       route=["forward"] * 5 + ["turn_left"] * 2)
    assert r.metrics["likelihood"] == "heuristic" and r.metrics["steps"] == 7
    assert r.true_poses[0, 2] != 0.0 and abs(r.true_poses[0, 2]) <= math.radians(10)


def test_map_quality_counts_right_cells():
    from isas_crawler.sim import scene_from_dict
    from isas_crawler.slam import GridSpec
    g = GridSpec.from_extent(0, 0, 1, 1, 0.1)
    truth = rasterise(scene_from_dict({"walls": [[[0.05, 0.55], [0.95, 0.55]]]}), g)
    assert truth.sum() == 10 and np.all(truth[5] == 1)
    ml = np.full(g.shape, -1, dtype=np.int8)
    ml[5] = 1  # the wall, right
    ml[2] = 0  # free, right
    ml[8, :5] = 1  # far from the wall, wrong
    q = map_quality(ml, truth)
    assert q["map_cells_known"] == 25 and math.isclose(q["map_accuracy"], 20 / 25)
    assert q["map_wall_recall"] == 1.0 and math.isclose(q["map_occupied_precision"], 10 / 15)


def test_bench_slam_json(capsys):
    from isas_crawler.cli import main
    rc = main(["bench", "slam", "--json", "--particles", "1,30", "--reference-particles", "1", "--steps", "3",
               "--budget", "5"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "bench slam: numba      N=    30" in captured.err  # progress goes to stderr, JSON alone to stdout
    out = json.loads(captured.out)
    assert out["scenario"]["cells"] == [200, 200] and out["scenario"]["beams"] == 4
    rows = {r["particles"]: r for r in out["results"]}
    assert set(rows) == {1, 30}
    for r in rows.values():
        assert r["updates_per_s"] > 0 and r["reference_updates_per_s"] > 0 and r["compile_s"] > 0
        assert math.isclose(r["speedup_vs_reference"], r["updates_per_s"] / r["reference_updates_per_s"])
        assert r["bytes_per_particle"] >= 200 * 200
    assert rows[30]["reference_scaled"] and not rows[1]["reference_scaled"]


def test_prior_map_gives_every_particle_the_scene():
    from isas_crawler import sim as simmod
    from isas_crawler.slam.experiment import PRIOR_Q, set_prior_map
    scene = simmod.load_scene(simmod.default_scene_path())
    f = make_filter(3, start=scene.start, walls=scene.walls, seed=1)
    truth = rasterise(scene, f.grid)
    for kind, occupied, free in (("truth", True, True), ("walls", True, False), ("free", False, True)):
        set_prior_map(f, scene, kind)
        for k in range(f.n):
            q = f.log_odds(k)
            assert bool((q[truth == 1] == PRIOR_Q).all()) == occupied and (q == PRIOR_Q).any() == occupied
            assert (q == -PRIOR_Q).any() == free and not (q[truth == 1] < 0).any()
    with pytest.raises(ValueError, match="prior_map"):
        set_prior_map(f, scene, "sketch")
    short = ["forward"] * 8 + ["turn_left"] * 3
    known = run_experiment(particles=50, seed=3, route=short, prior_map="truth").metrics
    assert known["prior_map"] == "truth" and known["max_error_m"] < 0.05
