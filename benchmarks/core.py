"""Numba core on the largest map (50015848, or a generated plan of its size without KTH data):
LiDAR scan + update, frontiers, cost map, distance field, IoU, and the cold start with the
Numba cache. Each against the plain NumPy/Python reference of mapexrl.reference for the ratio."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np

from mapexrl import frontiers, lidar, maps, metrics, planning, reference
from mapexrl.grid import new_observed_map

LARGEST = "50015848"


def largest_map() -> tuple[maps.Map, str]:
    if LARGEST in maps.available_maps():
        return maps.load_map(LARGEST), LARGEST
    from mapexrl.generator import generate_floor_plan
    plan = generate_floor_plan(10_004, height_m=44.0, width_m=133.0)
    print(f"(KTH map {LARGEST} not found: benchmarking a generated 44 x 133 m plan)")
    return maps.map_from_raw(plan.map_id, plan.occ_map, plan.valid_space), plan.map_id


def best_of(fn, repeat: int) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def fig(value, unit, target=None):
    return {"value": float(value), "unit": unit, "target": target}


COLD_START = textwrap.dedent("""
    import time
    t0 = time.perf_counter()
    from mapexrl import lidar, maps
    from mapexrl.grid import new_observed_map
    m = {load}
    L = lidar.Lidar(m.shape)
    obs = new_observed_map(m.shape)
    L.scan(m.ground_truth, obs, maps.sample_starts(m, 1, seed=0)[0])
    print(time.perf_counter() - t0)
""")


def run(quick: bool = False) -> dict:
    m, name = largest_map()
    out = {}
    starts = maps.sample_starts(m, 200, seed=0)
    L = lidar.Lidar(m.shape)
    obs = new_observed_map(m.shape)
    L.scan(m.ground_truth, obs, starts[0])  # JIT warm-up

    # 1. LiDAR scan + map update: mean over scans from 200 poses on a map filling up as it goes
    obs = new_observed_map(m.shape)
    t = time.perf_counter()
    for p in starts:
        L.scan(m.ground_truth, obs, p)
    numba_scan = (time.perf_counter() - t) / len(starts)
    out["lidar_scan_ms"] = fig(numba_scan * 1e3, "ms", "<= 1 ms")
    n_ref = 2 if quick else 5
    ref_obs = new_observed_map(m.shape)
    t = time.perf_counter()
    for p in starts[:n_ref]:
        reference.lidar_scan(m.ground_truth, ref_obs, p, L.dr, L.dc, L.steps)
    out["lidar_scan_speedup_vs_python"] = fig((time.perf_counter() - t) / n_ref / numba_scan, "x")

    # the partly explored map left by those 200 scans (its coverage is reported)
    out["bench_map_coverage"] = fig(metrics.coverage(obs, m.valid_space), "fraction")
    rep = 5 if quick else 20

    # 2. frontiers
    frontiers.find_frontiers(obs)
    t_f = best_of(lambda: frontiers.find_frontiers(obs), rep)
    out["frontiers_ms"] = fig(t_f * 1e3, "ms", "<= 5 ms")
    t_fr = best_of(lambda: reference.frontiers(obs), 1 if quick else 3)
    out["frontiers_speedup_vs_numpy"] = fig(t_fr / t_f, "x")

    # 3. cost map and distance field
    cost = planning.cost_map(obs)
    t_c = best_of(lambda: planning.cost_map(obs), rep)
    out["cost_map_ms"] = fig(t_c * 1e3, "ms")
    out["cost_map_speedup_vs_scipy"] = fig(best_of(lambda: reference.cost_map(obs), 3) / t_c, "x")
    planning.distance_field(cost, starts[0])
    t_d = best_of(lambda: planning.distance_field(cost, starts[1]), rep)
    out["distance_field_ms"] = fig(t_d * 1e3, "ms", "<= 30 ms")
    if not quick:
        t_dr = best_of(lambda: reference.distance_field(cost, starts[1]), 1)
        out["distance_field_speedup_vs_python"] = fig(t_dr / t_d, "x")

    # 4. IoU (ground-truth dilation cached per map, as the simulator uses it)
    metric = metrics.IoUMetric(m.ground_truth, m.valid_space)
    pred = np.random.default_rng(0).random(m.shape).astype(np.float32)
    metric(pred, obs)
    t_i = best_of(lambda: metric(pred, obs), rep)
    out["iou_ms"] = fig(t_i * 1e3, "ms", "<= 10 ms")
    t_ir = best_of(lambda: reference.iou(pred >= 0.5, obs, m.ground_truth, m.valid_space), 3)
    out["iou_speedup_vs_scipy"] = fig(t_ir / t_i, "x")

    # 5. cold start: a fresh process with the Numba cache filled by an earlier process
    load = (f"maps.load_map({LARGEST!r})" if name == LARGEST else
            "maps.map_from_raw('g', *(lambda p: (p.occ_map, p.valid_space))("
            "__import__('mapexrl.generator').generator.generate_floor_plan(10004, 44.0, 133.0)))")
    script = COLD_START.format(load=load)
    runs = []
    for _ in range(2):
        res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                             check=True)
        runs.append(float(res.stdout.strip().splitlines()[-1]))
    out["cold_start_to_first_scan_s"] = fig(runs[-1], "s", "< 2 s")
    return out
