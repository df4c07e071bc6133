#!/usr/bin/env python3
"""`make bench`: the project's benchmarks in one table, and out/bench.json.

Figures are measured here and now; ratios are taken within this one run (the machines are noisy):
firmware size against its budget, SLAM throughput against the numpy reference, twin speed and REST round trips,
and what the physical world costs `crawler sim` and the demo against the ideal one.
"""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "bench.json"


def firmware_size():
    rows = json.loads(subprocess.run([sys.executable, str(ROOT / "tools" / "firmware_size.py"), "--json"],
                                     check=True, capture_output=True, text=True).stdout)
    return [(f"firmware {r['what']}", f"{r['bytes']} B", f"goal {r['goal']} B, limit {r['limit']} B")
            for r in rows], rows


def slam():
    from isas_crawler.slam import bench
    result = bench.run()
    rows = [(f"SLAM {r['particles']} particles", f"{r['updates_per_s']:.1f} upd/s",
             f"{r['speedup_vs_reference']:.0f}x the numpy reference{' (scaled)' if r['reference_scaled'] else ''}, "
             f"{r['bytes_per_particle']} B/particle")
            for r in result["results"]]
    rows.append(("SLAM kernel compile (or cache load)", f"{result['results'][0]['compile_s']:.2f} s", "numba"))
    return rows, result


def laser():
    """FastSLAM over the Intel subset (datasets/intel): 30 particles, the median over 5 seeds (docs/slam.md)."""
    from isas_crawler.datasets import bench
    result = bench.run(particles=(30,), seeds=5, jobs=2)
    rows = []
    for r in result["rows"]:
        name = "laser Intel, odometry" if r["particles"] == 0 else f"laser Intel, {r['particles']} particles"
        rt = f", realtime x{r['realtime_factor']:.2f}" if "realtime_factor" in r else ""
        rows.append((name, f"{r['trans_err_mean']:.3f} m", f"goal <= 0.073 m (GMapping's poses){rt}, "
                                                           f"{r['relations_matched']} relations"))
    return rows, result


def laser_cost():
    """The laser filter's CPU per particle per scan on the Intel log's first 100 scans, in parts, and the hill
    climb's cache against none (one run, the same poses)."""
    from isas_crawler.datasets import bench
    r = bench.cost()
    mb = 1e6
    rows = [("laser per particle per scan", f"{r['ms_per_particle_scan']:.2f} ms",
             f"{r['particles']} particles, Intel's first {r['scans']} scans; end points in plain grids "
             f"{r['ms_per_particle_scan_dense']:.2f} ms "
             f"({r['ms_per_particle_scan_dense'] / r['ms_per_particle_scan']:.2f}x), same run: {r['same_run_dense']}"),
            ("laser memory per particle", f"{r['bytes_per_particle'] / mb:.2f} MB",
             f"end points in tiles: {r['end_point_bytes'] / mb:.2f} MB ({r['end_point_tiles']} tiles shared by all); "
             f"in plain grids {r['bytes_per_particle_dense'] / mb:.2f} MB "
             f"({r['bytes_per_particle_dense'] / r['bytes_per_particle']:.1f}x); grid {r['grid'][0]} x {r['grid'][1]}"),
            ("laser match (GMapping's climb)", f"{r['match_ms']:.2f} ms",
             f"{r['cache_speedup']:.1f}x faster than without its cache ({r['match_no_cache_ms']:.2f} ms), "
             f"same poses: {r['cache_same_poses']}; on plain grids {r['match_dense_ms']:.2f} ms"),
            ("laser map update", f"{r['map_update_ms']:.2f} ms", "per particle per scan"),
            ("laser mean end points", f"{r['hit_update_ms']:.3f} ms", "per particle per scan (tiles)"),
            ("laser resampling copy", f"{r['resample_copy_ms']:.2f} ms",
             f"per particle copied (map + end points' table); plain grids {r['resample_copy_dense_ms']:.2f} ms")]
    return rows, r


def twin():
    from isas_crawler.twin import bench
    return bench.run()


def physics():
    """The physical world's cost: `crawler sim` and the demo's first motions, ideal and physical (issue 13)."""
    from isas_crawler.runs import bench
    return bench.run()


def main():
    table, results = [], {}
    for name, part in (("firmware_size", firmware_size), ("slam", slam), ("laser", laser), ("laser_cost", laser_cost),
                       ("twin", twin), ("physics", physics)):
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        rows, results[name] = part()
        table += rows
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2) + "\n")
    width = max(len(r[0]) for r in table)
    print(f"\n{'benchmark':{width}s}  {'value':>14s}  reference")
    for name, value, ref in table:
        print(f"{name:{width}s}  {value:>14s}  {ref}")
    print(f"written: {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
