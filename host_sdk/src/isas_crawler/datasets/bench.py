"""The laser figures of docs/slam.md: FastSLAM over the whole Intel subset (datasets/intel/ in the repository), per
particle count the median over seeds of Kümmerle's metric and of the realtime factor, and the odometry baseline.

    python -m isas_crawler.datasets.bench [--particles 30,100,1000] [--seeds 5] [--first-half] [--jobs 2]

`make bench` runs 30 particles over 5 seeds, and `cost`: the CPU per particle per scan, in parts. --first-half runs
the first half of the used scans only (and scores the relations that fall in it): the half on which the parameters
were chosen.
"""
from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

INTEL = ("intel-910.clf.gz", "intel.relations.gz")


def intel_paths():
    from ..checkout import DATASETS_DIR
    base = DATASETS_DIR / "intel"
    log, rel = base / INTEL[0], base / INTEL[1]
    if not log.exists():
        raise FileNotFoundError(f"{log} is missing: the Intel subset ships in the repository's datasets/intel/ "
                                f"(docs/datasets.md)")
    return log, rel


def odometry_baseline(first_half=False):
    from .carmen import read_carmen, with_odometry
    from .relations import read_relations, score_relations
    from .run import LaserFilter, select_scans
    log, rel = intel_paths()
    cfg = LaserFilter()
    used = select_scans(with_odometry(read_carmen(log)), cfg.min_travel, cfg.min_turn)
    if first_half:
        used = used[:len(used) // 2]
    s = score_relations([u.timestamp for u in used], [u.odom for u in used], read_relations(rel))
    return {"particles": 0, "scans_used": len(used), **s.as_dict()}


def one_run(args):
    """(particles, seed, first_half) -> the summary dict of one run (in a worker process)."""
    import os
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from .carmen import read_carmen, with_odometry
    from .relations import read_relations
    from .run import LaserFilter, run_log, select_scans
    n, seed, first_half = args
    log, rel = intel_paths()
    scans = with_odometry(read_carmen(log))
    cfg = LaserFilter()
    first = len(select_scans(scans, cfg.min_travel, cfg.min_turn)) // 2 if first_half else None
    r = run_log(str(log), particles=n, seed=seed, relations=read_relations(rel), scans=scans, first=first, cfg=cfg)
    return {**r.summary(), "seed": seed}


def cost(particles=30, first=100, seed=0, repeat=3):
    """CPU per particle per scan (ms, process time: run with NUMBA_NUM_THREADS=1) and memory per particle: the
    filter over the first `first` used scans of the Intel log with the mean end points in copy-on-write tiles (the
    default) and in plain grids ("dense", the layout before them), one after the other; then the next scan's parts
    on the tiled filter as it stands, each the best of `repeat`: GMapping's match with the climb's cache and
    without it (the same results), the same match on the plain grids, the map update, the mean end points' update,
    and a resampling copy (map and mean end points, per particle copied)."""
    import numpy as np
    from ..slam import kernels, proposal
    from ..slam.beams import beam_array, range_array
    from ..slam.sensor_model import MODE_MAP_ONLY
    from .carmen import read_carmen, with_odometry
    from .run import LaserFilter, beams_of, odometry_step, run_log, select_scans
    log, _ = intel_paths()
    scans = with_odometry(read_carmen(log))
    cfg = LaserFilter()
    used = select_scans(scans, cfg.min_travel, cfg.min_turn)
    runs = {}
    for layout in ("dense", "tiles"):
        run_log(str(log), particles=2, seed=seed, scans=scans, first=3, cfg=cfg, end_points=layout)  # compiled first
        t = time.process_time()
        r = run_log(str(log), particles=particles, seed=seed, scans=scans, first=first, cfg=cfg, end_points=layout)
        runs[layout] = ((time.process_time() - t) * 1e3 / (particles * first), r)
    whole, slam = runs["tiles"][0], runs["tiles"][1].slam
    dense = runs["dense"][1].slam
    same_run = bool(np.array_equal(runs["dense"][1].trajectory, runs["tiles"][1].trajectory)
                    and np.array_equal(dense.log_weights, slam.log_weights)
                    and np.array_equal(dense.hits, slam.hits.dense()))
    beams = beam_array(beams_of(used[first], cfg))
    z = range_array(used[first].ranges, len(beams))
    ends = proposal.scan_ends(beams, z, slam.grid.res)
    mean, _ = odometry_step(used[first - 1].odom, used[first].odom, cfg)
    start = slam.poses.copy()
    kernels.propagate(start, np.zeros_like(start), mean, np.zeros((3, 3)))
    settings, g, n = slam._settings, slam.grid.geometry, slam.n

    def best(fn):
        times = []
        for _ in range(repeat):
            t = time.process_time()
            fn()
            times.append(time.process_time() - t)
        return min(times) * 1e3

    def match(ways, hits):
        poses = start.copy()
        proposal.gm_match(slam.maps, hits, g, poses, ends, settings, np.zeros(n), np.zeros(n, np.int64), ways)
        return poses

    tiles = slam.hits.arrays
    same = np.array_equal(match(proposal.CACHE_WAYS, tiles), match(0, tiles))
    same_dense = np.array_equal(match(proposal.CACHE_WAYS, tiles), match(proposal.CACHE_WAYS, dense.hits))
    cached, uncached = best(lambda: match(proposal.CACHE_WAYS, tiles)), best(lambda: match(0, tiles))
    on_dense = best(lambda: match(proposal.CACHE_WAYS, dense.hits))
    model = slam.model.arrays(MODE_MAP_ONLY)  # as the filter updates the maps after a match
    mapped = best(lambda: kernels.scan_update(slam.maps, g, start, beams, z, model, np.zeros(n)))

    def on_copy(fn):  # fn(a copy of the mean end points), best of `repeat` (ms): each run starts from the same tiles
        times = []
        for _ in range(repeat):
            h = copy.deepcopy(slam.hits)
            t = time.process_time()
            fn(h)
            times.append(time.process_time() - t)
        return min(times) * 1e3

    hits = on_copy(lambda h: h.update(g, start, ends))
    src, dst = np.arange(n // 2), np.arange(n // 2, 2 * (n // 2))
    # a resampling copy: the map, and the mean end points' table (the copy then shares its source's tiles)
    copied = on_copy(lambda h: (kernels.copy_maps(slam.maps, src, dst), h.share(src, dst)))
    copied_dense = best(lambda: (kernels.copy_maps(dense.maps, src, dst),
                                 kernels.copy_maps(dense.hits.reshape(n, -1).view(np.int8), src, dst)))
    return {"particles": n, "scans": first, "ms_per_particle_scan": whole,
            "ms_per_particle_scan_dense": runs["dense"][0], "same_run_dense": same_run,
            "match_ms": cached / n, "match_no_cache_ms": uncached / n, "cache_speedup": uncached / cached,
            "cache_same_poses": bool(same), "match_dense_ms": on_dense / n, "dense_same_poses": bool(same_dense),
            "map_update_ms": mapped / n, "hit_update_ms": hits / n, "resample_copy_ms": copied / max(len(src), 1),
            "resample_copy_dense_ms": copied_dense / max(len(src), 1),
            "bytes_per_particle": slam.bytes_per_particle, "bytes_per_particle_dense": dense.bytes_per_particle,
            "map_bytes": slam.grid.bytes_per_map, "end_point_bytes": -(-slam.hits.nbytes // n),
            "end_point_tiles": slam.hits.tiles_used, "grid": list(slam.grid.shape)}


def run(particles=(30,), seeds=5, first_half=False, jobs=1, progress=None):
    progress = progress or (lambda msg: print(msg, file=sys.stderr, flush=True))
    work = [(n, s, first_half) for n in particles for s in range(seeds)]
    t0 = time.perf_counter()
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            runs = []
            for r in pool.map(one_run, work):
                runs.append(r)
                progress(f"intel: {r['particles']} particles, seed {r['seed']}: {r['trans_err_mean']:.3f} m, "
                         f"realtime x{r['realtime_factor']}")
    else:
        runs = []
        for w in work:
            runs.append(one_run(w))
            r = runs[-1]
            progress(f"intel: {r['particles']} particles, seed {r['seed']}: {r['trans_err_mean']:.3f} m, "
                     f"realtime x{r['realtime_factor']}")
    rows = [odometry_baseline(first_half)]
    for n in particles:
        mine = [r for r in runs if r["particles"] == n]
        med = {k: statistics.median(r[k] for r in mine) for k in ("trans_err_mean", "trans_err_std",
                                                                 "rot_err_mean_deg", "rot_err_std_deg", "wall_s",
                                                                 "realtime_factor")}
        rows.append({"particles": n, "seeds": len(mine), "scans_used": mine[0]["scans_used"],
                     "relations_matched": mine[0]["relations_matched"], **med,
                     "trans_err_by_seed": [r["trans_err_mean"] for r in mine]})
    return {"log": INTEL[0], "first_half": first_half, "wall_s": time.perf_counter() - t0, "rows": rows,
            "runs": runs}


def table(result) -> str:
    lines = ["| particles | translational error (m) | rotational error (°) | relations | realtime factor | "
             "error per seed (m) |", "|---|---|---|---|---|---|"]
    for r in result["rows"]:
        name = "odometry" if r["particles"] == 0 else str(r["particles"])
        rt = f"{r['realtime_factor']:.2f}" if "realtime_factor" in r else "-"
        seeds = ", ".join(f"{v:.3f}" for v in r.get("trans_err_by_seed", [])) or "-"
        lines.append(f"| {name} | {r['trans_err_mean']:.3f} ± {r['trans_err_std']:.3f} | "
                     f"{r['rot_err_mean_deg']:.2f} ± {r['rot_err_std_deg']:.2f} | {r['relations_matched']} | "
                     f"{rt} | {seeds} |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--particles", default="30", help="particle counts, comma-separated (default 30)")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-half", action="store_true")
    p.add_argument("--jobs", type=int, default=1, help="worker processes, one numba thread each")
    p.add_argument("--json", action="store_true")
    p.add_argument("--cost", action="store_true", help="the CPU per particle per scan, in parts (bench.cost)")
    a = p.parse_args(argv)
    if a.cost:
        print(json.dumps(cost(int(a.particles.split(",")[0])), indent=1))
        return 0
    result = run(tuple(int(v) for v in a.particles.split(",")), a.seeds, a.first_half, a.jobs)
    print(json.dumps(result, indent=1) if a.json else table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
