"""`make bench`'s physical-world part (runs/bench.py): it runs `crawler sim` in both worlds and reports the ratio.
The speed itself is measured by `make bench`, not here."""

from isas_crawler.runs import bench


def test_the_physics_bench_runs_both_worlds_and_reports_their_ratio():
    rows, results = bench.run(particles=20, repeats=1, demo=False)
    sim = results["sim"]
    assert sim["ratio"] == sim["physical"]["median_s"] / sim["ideal"]["median_s"] > 0
    assert results["sim_route_steps"] == 113 and len(sim["ideal"]["runs_s"]) == 1
    names = [r[0] for r in rows]
    assert names == ["crawler sim, ideal world", "crawler sim, physical world", "crawler sim, physical / ideal"]
    assert "demo" not in results
