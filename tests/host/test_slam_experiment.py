"""The simulated experiment (SimCrawler + FastSLAM) and the benchmark command, end to end but small."""
import json
import math

import numpy as np
import pytest

from isas_crawler.physics import Physics
from isas_crawler.slam.experiment import MAP_MARGIN, make_filter, map_quality, rasterise, run_experiment

IDEAL = Physics.ideal()  # the report's experiment; the physical world: test_physical_world_table


def test_experiment_on_the_default_scene_and_route():
    r = run_experiment(physics=IDEAL, particles=100, seed=4)
    m = r.metrics
    for key in ("particles", "steps", "final_error_m", "max_error_m", "mean_error_m", "seed"):
        assert key in m
    assert m["particles"] == 100 and m["seed"] == 4 and m["steps"] == len(r.motions) > 50
    assert r.true_poses.shape == r.est_poses.shape == (m["steps"] + 1, 3)
    np.testing.assert_allclose(r.errors, np.hypot(*(r.est_poses[:, :2] - r.true_poses[:, :2]).T))
    assert m["max_error_m"] == r.errors.max() and m["final_error_m"] == r.errors[-1]
    # the estimate is the weighted mean pose (FastSLAM.estimate); the best particle's errors stand beside it
    np.testing.assert_allclose(r.est_poses[-1], r.slam.mean_pose)
    best = np.hypot(*(r.best_poses[:, :2] - r.true_poses[:, :2]).T)
    assert m["best_particle_max_error_m"] == best.max() and m["best_particle_final_error_m"] == best[-1]
    odo = run_experiment(physics=IDEAL, particles=1, seed=4).metrics
    assert m["max_error_m"] < 0.12 and m["mean_error_m"] < odo["mean_error_m"]
    assert m["map_accuracy"] > 0.85 and m["map_wall_recall"] > 0.3
    json.dumps(m)  # metrics.json must serialise


def test_make_filter_covers_walls_and_start_and_averages_the_noise():
    from isas_crawler.calibration import default_calibration
    cal = default_calibration()
    walls = [[[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]]]
    f = make_filter(3, cal, start=(1.4, 0.2, 0.1), walls=walls, seed=2, readings=4)
    g = f.grid
    assert g.x0 == -MAP_MARGIN and g.y0 == -MAP_MARGIN
    assert g.x0 + g.width * g.res >= 1.4 + MAP_MARGIN - 1e-9 and g.y0 + g.height * g.res >= 0.5 + MAP_MARGIN - 1e-9
    assert f.beams[0, 6] == cal.sonar_noise.sigma0 / 2 and f.n == 3 and np.allclose(f.poses, [1.4, 0.2, 0.1])
    free = make_filter(2, cal, start=(0.0, 0.0, 0.0), size=2.0)  # no walls: a square around the start
    assert free.grid.width * free.grid.res == 2.0 and free.grid.x0 == -1.0


def test_unknown_start_heading_and_heuristic_run():
    r = run_experiment(physics=IDEAL, particles=100, seed=1, unknown_heading=math.radians(10), likelihood="heuristic",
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
    known = run_experiment(physics=IDEAL, particles=50, seed=3, route=short, prior_map="truth").metrics
    assert known["prior_map"] == "truth" and known["max_error_m"] < 0.05


def test_accuracy_table_on_held_out_seeds_in_worker_processes(capsys):
    """--first-seed picks the seeds, --jobs runs them in worker processes with the same figures as in-process."""
    from isas_crawler.slam import accuracy

    one = accuracy.run(seeds=2, particles=(20,), first_seed=5, jobs=1, progress=lambda m: None)
    two = accuracy.run(seeds=2, particles=(20,), first_seed=5, jobs=2, progress=lambda m: None)
    assert [r["first_seed"] for r in one] == [5] * len(one) and len(one) == 4  # sonar, heuristic x heading known, +-10
    for a, b in zip(one, two):
        assert a == b
    direct = [run_experiment(physics=IDEAL, particles=20, seed=s).metrics for s in (5, 6)]
    row = one[0]
    assert (row["likelihood"], row["start_heading"]) == ("sonar", "known")
    assert row["max_error_m"] == pytest.approx(float(np.median([m["max_error_m"] for m in direct])))
    assert row["best_particle_max_error_m"] == pytest.approx(float(np.median([m["best_particle_max_error_m"]
                                                                              for m in direct])))
    text = accuracy.table(one)
    assert "best particle: final / max" in text and text.count("\n") == len(one) + 1
    assert accuracy.main(["--seeds", "1", "--particles", "1", "--first-seed", "3"]) == 0
    assert "| 1 | - | known |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        accuracy.main(["--jobs", "0"])


def test_accuracy_model_option_changes_one_field_and_refuses_bad_ones():
    from isas_crawler.slam import accuracy
    from isas_crawler.slam.sensor_model import SensorModel

    m = accuracy.sensor_model(["cell_var=0.25", "temper=0.4"])
    assert (m.cell_var, m.temper, m.w_hit) == (0.25, 0.4, SensorModel().w_hit)
    for bad in (["cellvar=1"], ["temper"], ["temper=x"], ["temper=2"], ["w_tentative=0"], ["w_tentative=1.5"],
                ["l_confirmed=0"]):
        with pytest.raises(ValueError):
            accuracy.sensor_model(bad)
    with pytest.raises(SystemExit):
        accuracy.main(["--model", "temper=2"])


def test_particle_spread_is_the_nearest_particle_and_the_weighted_median():
    from isas_crawler.slam.experiment import particle_spread

    f = make_filter(4, start=(0.0, 0.0, 0.0), seed=1)
    f.poses[:] = [[0.03, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, -0.05, 0.0], [0.2, 0.0, 0.0]]
    f.log_weights[:] = np.log([0.1, 0.3, 0.4, 0.2])
    # sorted by error: 0.01 (w 0.3), 0.03 (0.1), 0.05 (0.4) -> half the weight is reached at 0.05
    nearest, half = particle_spread(f, (0.0, 0.0, 0.0))
    assert nearest == pytest.approx(0.01) and half == pytest.approx(0.05)
    m = run_experiment(physics=IDEAL, particles=30, seed=2, route=["forward"] * 5).metrics
    assert 0 <= m["nearest_particle_max_error_m"] <= m["half_weight_max_error_m"]


def test_belief_quantile_is_the_weight_nearer_the_mean_than_the_truth():
    """The weighted mean is (0, -3.8 cm); three particles lie 3.9-4.8 cm from it (weight 0.8), one 16.2 cm. A truth
    5 cm from the mean is beyond the three and inside the fourth: 0.8 of the weight is nearer the mean."""
    from isas_crawler.slam.experiment import belief_quantile

    f = make_filter(4, start=(0.0, 0.0, 0.0), seed=1)
    f.poses[:] = [[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, -0.2, 0.0]]
    f.log_weights[:] = np.log([0.3, 0.3, 0.2, 0.2])
    mean = np.array([0.0, 0.2 * 0.01 - 0.2 * 0.2])  # (0, -0.038)
    truth = (0.0, mean[1] + 0.05, 0.0)  # 5 cm above the mean: the far particle is 16.2 cm below it
    d = np.hypot(f.poses[:, 0] - mean[0], f.poses[:, 1] - mean[1])
    assert (d[:3] < 0.05).all() and d[3] > 0.05
    assert belief_quantile(f, truth) == pytest.approx(0.8)
    assert belief_quantile(f, (0.0, mean[1], 0.0)) == 0.0  # the truth at the mean: no weight is nearer
    m = run_experiment(physics=IDEAL, particles=30, seed=2, route=["forward"] * 5).metrics
    assert 0.0 <= m["truth_beyond_belief_share"] <= 1.0
    assert run_experiment(physics=IDEAL, particles=1, seed=2, route=["forward"] * 2).metrics["truth_beyond_belief_share"] is None


def test_experiment_with_the_gyro_keeps_the_true_path_and_the_heading():
    """gyro=True: the same true path (the gyro draws from its own stream), and odometry plus gyro holds the heading
    far better than odometry alone (0.3 degrees per motion against the gait's 1.3 to 4.6)."""
    from isas_crawler.slam import accuracy

    plain = run_experiment(physics=IDEAL, particles=1, seed=8)
    gyro = run_experiment(physics=IDEAL, particles=1, seed=8, gyro=True)
    assert np.array_equal(plain.true_poses, gyro.true_poses) and gyro.metrics["gyro"] and not plain.metrics["gyro"]
    def heading_errors(r):
        return np.abs((r.est_poses[:, 2] - r.true_poses[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    # the gyro's error walks: 0.3 degrees times sqrt(113 motions) is 3.2 degrees at the end
    assert heading_errors(gyro).max() < math.radians(10) < math.radians(20) < heading_errors(plain).max()
    assert gyro.metrics["max_error_m"] < plain.metrics["max_error_m"]
    rows = accuracy.run(seeds=1, particles=(1,), first_seed=8, gyro=True, progress=lambda m: None)
    assert rows[0]["likelihood"] == "- + gyro" and rows[0]["gyro"]
    assert rows[0]["max_error_m"] == pytest.approx(gyro.metrics["max_error_m"])


def test_strict_map_quality_counts_free_cells_behind_walls_wrong():
    from isas_crawler.slam.experiment import interior
    from isas_crawler.slam.grid import GridSpec
    from isas_crawler.sim import scene_from_dict
    box = scene_from_dict({"walls": [[[0, 0], [0.4, 0], [0.4, 0.4], [0, 0.4], [0, 0]]], "start": [0.2, 0.2, 0]})
    grid = GridSpec.from_extent(-0.2, -0.2, 0.6, 0.6, 0.02)
    truth = rasterise(box, grid)
    inside = interior(truth, grid, box.start)
    r, c = grid.world_to_cell(np.array([0.2, 0.5]), np.array([0.2, 0.2]))
    assert inside[r[0], c[0]] and not inside[r[1], c[1]]
    ml = np.where(truth == 1, 1, 0).astype(np.int8)  # every cell classified: walls occupied, the rest free
    q = map_quality(ml, truth, inside)
    outside = int(((truth == 0) & ~inside).sum())
    assert q["map_free_outside"] == outside > 0
    assert q["map_accuracy"] == 1.0 > q["map_strict_accuracy"]
    assert q["map_strict_accuracy"] == pytest.approx(1 - outside / ml.size)


def test_physical_world_table(capsys):
    """accuracy --worlds: the ideal and the physical world side by side, the strict map quality, heading errors."""
    from isas_crawler.slam import accuracy
    worlds = ("ideal", "physical", "physical, gyro", "physical, gyro calibrated")
    rows = accuracy.run_worlds(seeds=1, first_seed=3, scenes=("gap",), worlds=worlds, particles=20, jobs=1,
                               progress=lambda m: None)
    assert [r["world"] for r in rows] == list(worlds)
    scene, route = accuracy._scene_and_route("gap")
    direct = run_experiment(scene, route, 20, 3).metrics
    assert direct["world"] == "physical" and not direct["gyro"]
    assert rows[1]["max_error_m"] == pytest.approx(direct["max_error_m"])
    assert rows[2]["max_error_m"] == pytest.approx(run_experiment(scene, route, 20, 3, gyro=True).metrics["max_error_m"])
    calibrated = run_experiment(scene, route, 20, 3, gyro=True, calibrate_gyro=True).metrics
    assert rows[3]["max_error_m"] == pytest.approx(calibrated["max_error_m"]) and calibrated["gyro_scale_calibrated"]
    with pytest.raises(ValueError, match="unknown world"):
        accuracy.run_worlds(seeds=1, worlds=("physical, laser",))
    for r in rows:
        assert 0 < r["map_strict_accuracy"] <= r["map_accuracy"] <= 1 and r["max_heading_error_deg"] >= 0
        assert 0 < r["published_map_strict_accuracy"] <= 1 and 0 < r["published_map_cells_known"]
    assert rows[1]["published_map_strict_accuracy"] == pytest.approx(direct["published_map_strict_accuracy"])
    text = accuracy.world_table(rows)
    assert "| gap | physical |" in text and "published map: strict quality" in text
    assert (f"| {rows[1]['best_particle_final_error_m'] * 100:.1f} / {rows[1]['best_particle_max_error_m'] * 100:.1f} |"
            in text and rows[1]["best_particle_max_error_m"] == pytest.approx(direct["best_particle_max_error_m"]))
    assert f"{rows[1]['published_map_strict_accuracy'] * 100:.1f} % / {rows[1]['published_map_cells_known']:.0f}" in text
