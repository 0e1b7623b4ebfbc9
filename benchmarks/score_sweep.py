"""The sweep behind the choice of the prediction score (issue 14): the planning-value protocol of
``mapexrl.planning_value`` on maps that are not test maps, scoring many sums and stop thresholds
on the same decisions (what the library's benchmark does for its two uncertainties only).

    python -m benchmarks.score_sweep PREDICTOR PICKLE [MAPS] [STOPS]

MAPS: ``train`` (the KTH training maps) or ``A-B`` (generated plans of seeds A..B-1, default
71000-71008); STOPS: comma-separated stop thresholds (default 0.5,0.65,0.8; 0.8 is always
added, the ground-truth visibility uses it). Printed: Spearman rho and top-1 of each (sum @ stop threshold) with the paired
bootstrap CI of its rho minus the utility score's, the visible ratios, the free-cell probability.
Sums: ``var`` (across-member variance), ``pq`` (p(1 - p) of the mean), ``err`` (min(p, 1 - p)),
``var+pq``, ``unk`` (unknown cells), ``sqrtvar``, on unknown cells. The outputs of session 9 are in
``results/planning_value/sweep/``. Never run it on the test maps to choose anything."""
import dataclasses, json, math, sys, time, pickle
import numpy as np, torch
from mapexrl.config import Config
from mapexrl.starts import load_eval_starts
from mapexrl.planning_value import (wrong_cells, realised_gain, spearman, top1_ratio,
                                    PlanningValueConfig, _predictor_for, paired_bootstrap_ci,
                                    parse_maps)
from mapexrl.scoring import FrontierRaycaster
from mapexrl.simulator import Simulator
from mapexrl.planners import NearestFrontier
from mapexrl.lidar import Lidar
from mapexrl.grid import UNKNOWN


def main() -> None:
    pred_name, out = sys.argv[1], sys.argv[2]
    arg = sys.argv[3] if len(sys.argv) > 3 else "71000-71008"
    torch.set_num_threads(1)
    cfg = Config(); pv = PlanningValueConfig()
    maps_ = parse_maps(arg if arg == "train" else f"generated:{arg}")
    starts = load_eval_starts(maps_, n=pv.starts_per_map)
    THR = tuple(sorted({0.8, *(float(x) for x in sys.argv[4].split(","))})) if len(sys.argv) > 4 \
        else (0.5, 0.65, 0.8)
    rows = []
    t0 = time.time()
    for m in maps_:
        lidar = Lidar(m.shape, cfg.lidar, cfg.grid)
        rcs = {t: FrontierRaycaster(m.shape, dataclasses.replace(cfg.scoring, stop_probability=t), m.resolution_m) for t in THR}
        truth = rcs[0.8]
        for i, start in enumerate(starts[m.map_id]):
            sim = Simulator(m, _predictor_for(pred_name, m), cfg)
            sim.reset(start); taken = 0; planner = NearestFrontier()
            while taken < pv.max_decisions:
                d = sim.decide()
                if d is None: break
                idx = sim.decisions - 1
                if idx % pv.decision_every == 0 and d.candidate.sum() >= pv.min_candidates:
                    c = d.candidate
                    wrong = wrong_cells(d.mean, d.observed, sim.metric)
                    gain = realised_gain(d, lidar, m.ground_truth, wrong)[c]
                    cen = d.centres[c]; pm = np.maximum(d.path_m[c], d.resolution_m)
                    unk = (d.observed == UNKNOWN).astype(np.float32)
                    mean = d.mean.astype(np.float32); var = d.variance.astype(np.float32)
                    pq = (mean * (1 - mean)) * unk
                    err = np.minimum(mean, 1 - mean) * unk
                    us = {"var": var, "pq": pq, "err": err, "var+pq": var + pq, "unk": unk,
                          "sqrtvar": np.sqrt(np.maximum(var, 0))}
                    r = {"map": m.map_id, "start": i, "dec": idx, "gain": gain, "utility": d.utility[c]}
                    for t, rc in rcs.items():
                        for name, u in us.items():
                            _, s, vis = rc.raycast(d.observed, mean, u, cen)
                            r[f"{name}@{t}"] = s / pm
                        r[f"vis@{t}"] = vis
                    tm = m.ground_truth.astype(np.float32)
                    r["truevis"] = truth.raycast(d.observed, tm, tm, cen)[2]
                    fu = (d.observed == UNKNOWN) & ~m.ground_truth & m.building_mask
                    r["free_p"] = float(mean[fu].mean()) if fu.any() else math.nan
                    rows.append(r); taken += 1
                sim.drive(d, planner.choose(d))
        print(m.map_id, len(rows), round(time.time() - t0), flush=True)
    pickle.dump(rows, open(out, "wb"))
    keys = [k for k in rows[0] if "@" in k and not k.startswith("vis")] + ["utility"]
    res = {}
    for k in keys:
        rho = [spearman(r[k], r["gain"]) for r in rows]
        ok = [j for j, x in enumerate(rho) if not math.isnan(x)]
        t1 = [top1_ratio(r[k], r["gain"]) for r in rows]
        res[k] = (np.mean([rho[j] for j in ok]), np.nanmean(t1))
    ru = np.array([spearman(r["utility"], r["gain"]) for r in rows])
    for k, (a, b) in sorted(res.items(), key=lambda kv: -kv[1][0]):
        rp = np.array([spearman(r[k], r["gain"]) for r in rows]); ok = ~np.isnan(rp)
        lo, hi = paired_bootstrap_ci(rp[ok], ru[ok])
        print(f"{k:14s} rho {a:.3f} top1 {b:.3f} gap CI [{lo:+.3f},{hi:+.3f}]")
    for t in THR:
        print("vis ratio", t, np.median(np.concatenate([r[f"vis@{t}"][:, 0] / np.maximum(r["truevis"][:, 0], 1) for r in rows])))
    print("free_p", np.nanmean([r["free_p"] for r in rows]), "decisions", len(rows))


if __name__ == "__main__":
    main()
