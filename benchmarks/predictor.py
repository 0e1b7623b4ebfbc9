"""Predictor figures: one ensemble call on the largest test map, its quality on the test maps
(IoU gain over the observed map alone and over wall thickening at 20/40/60/80 % coverage, the
variance's AUROC), and the training times recorded in the weights' manifest."""
from __future__ import annotations

import json
import time
from typing import Callable

import numpy as np

from mapexrl import evaluation, maps
from mapexrl.grid import new_observed_map
from mapexrl.lidar import Lidar
from mapexrl.prediction import quality
from mapexrl.prediction.ensemble import DEFAULT_WEIGHTS, EnsemblePredictor
from mapexrl.sources import maps_for

from .core import best_of, fig, largest_map


#: issue 14's bars on the building-held-out quality (a new building is what the artifact is
#: judged on)
IOU_TARGETS = {"predictor_held_out_iou_at_20": ">= 0.435", "predictor_held_out_iou_at_40": ">= 0.62"}


def quality_figures(q, method: str, prefix: str, observed: bool = True) -> dict:
    """The quality bars of ``method`` in a table of :func:`quality.evaluate_quality`."""
    out = {}
    piv = q.pivot_table(index="level", columns="method", values="iou", aggfunc="mean")
    gain = piv[method] - piv["observed"]
    gain_thick = piv[method] - piv["thicken"]
    mid = [lv for lv in piv.index if 0.39 < lv < 0.61]
    out[f"{prefix}_gain_vs_observed_40_60"] = fig(gain[mid].mean(), "IoU", ">= +0.15")
    out[f"{prefix}_gain_vs_thicken_40_60"] = fig(gain_thick[mid].mean(), "IoU", ">= +0.05")
    out[f"{prefix}_min_gain_vs_observed"] = fig(gain.min(), "IoU", ">= 0 at every level")
    for lv in piv.index:
        key = f"{prefix}_iou_at_{int(round(lv * 100))}"
        out[key] = fig(piv.loc[lv, method], "IoU", IOU_TARGETS.get(key))
        if observed:
            out[f"{prefix}_observed_iou_at_{int(round(lv * 100))}"] = fig(piv.loc[lv, "observed"], "IoU")
    rows = q[q.method == method]
    # issue 14 retired the AUROC >= 0.75 bar: a diagnostic now
    out[f"{prefix}_variance_auroc"] = fig(np.nanmean(rows.auroc), "AUROC")
    out[f"{prefix}_variance_auroc_50cm"] = fig(np.nanmean(rows.auroc_tol),
                                               "AUROC, errors within the metric's 50 cm forgiven")
    return out


def held_out_quality(predictors_of: Callable[[str], dict], quick: bool = False):
    """The quality table (:func:`quality.evaluate_quality`) of the test maps, each building's maps
    scored by ``predictors_of(building)`` (name -> predictor) on the same snapshots."""
    import pandas as pd

    from mapexrl.maps import building_of
    from mapexrl.prediction.held_out import test_buildings
    test = maps_for("test").maps
    starts = evaluation.load_eval_starts(test)
    parts = []
    for b in test_buildings():
        ms = [m for m in test if building_of(m.map_id) == b]
        snaps = quality.test_snapshots(ms, starts, n_starts=1 if quick else 3)
        parts.append(quality.evaluate_quality(ms, snaps, predictors_of(b)))
    return pd.concat(parts)


def run_held_out(quick: bool = False, root=None, prefix: str = "predictor_held_out") -> dict:
    """The same quality bars for the building-held-out ensembles: each test map scored with the
    ensemble that never saw a floor of its building (mapexrl.prediction.held_out), those under
    ``root`` (default ``weights/predictor_held_out``)."""
    from mapexrl.artifacts import HELD_OUT_ROOT
    from mapexrl.prediction.held_out import test_buildings
    root = HELD_OUT_ROOT if root is None else root
    missing = [b for b in test_buildings() if not (root / b / "manifest.json").exists()]
    if missing:
        print(f"(no held-out ensembles for {', '.join(missing)} in {root}: skipped)")
        return {}
    q = held_out_quality(
        lambda b: {"ensemble_held_out": EnsemblePredictor(root / b, device="cpu", threads=2)}, quick)
    return quality_figures(q, "ensemble_held_out", prefix, observed=False)


def run(quick: bool = False, weights_dir=DEFAULT_WEIGHTS, prefix: str = "predictor") -> dict:
    if not (weights_dir / "manifest.json").exists():
        print(f"(no predictor weights in {weights_dir}: predictor benchmarks skipped)")
        return {}
    out = {}
    ens = EnsemblePredictor(weights_dir, device="cpu", threads=2)
    m, _ = largest_map()
    obs = new_observed_map(m.shape)
    lidar = Lidar(m.shape)
    for s in maps.sample_starts(m, 10, seed=0):
        lidar.scan(m.ground_truth, obs, s)
    ens.predict(obs)
    out[f"{prefix}_ensemble_call_ms"] = fig(best_of(lambda: ens.predict(obs), 3 if quick else 10) * 1e3,
                                            "ms", "<= 150 ms")
    manifest = json.loads((weights_dir / "manifest.json").read_text())
    if manifest.get("arch") == "ffc_unet":   # pretrained trunk + fine-tuned members
        out[f"{prefix}_pretrain_time_min"] = fig(manifest["trunk"]["train_time_s"] / 60,
                                                 "min (recorded at training)", "<= 150 min a run")
        out[f"{prefix}_finetune_time_min"] = fig(manifest["finetune_time_s"] / 60,
                                                 "min (recorded at training, all members)")
        out[f"{prefix}_pretrain_plans"] = fig(manifest["trunk"]["plans_seen"], "generated plans")
    else:
        out[f"{prefix}_train_time_min"] = fig(manifest["train_time_s"] / 60, "min (recorded at training)",
                                              "<= 60 min" if manifest["profile"] == "paper" else "<= 3 min")
        out[f"{prefix}_snapshots"] = fig(manifest["n_snapshots"], "snapshots")
    out.update(test_quality(ens, prefix, quick))
    if prefix == "predictor":
        # the quick profile from scratch: data generation (empty cache) and three members
        import tempfile
        from mapexrl.prediction.ensemble import train_ensemble
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            train_ensemble(f"{tmp}/w", profile="quick", cache_dir=f"{tmp}/cache", progress=False)
            out["predictor_quick_profile_total_s"] = fig(time.perf_counter() - t, "s", "<= 180 s")
    return out


def test_quality(ens, prefix: str, quick: bool = False) -> dict:
    """The quality figures of ``ens`` on the test snapshots, named ``<prefix>_...``."""
    test = maps_for("test").maps
    snaps = quality.test_snapshots(test, evaluation.load_eval_starts(test), n_starts=1 if quick else 3)
    q = quality.evaluate_quality(test, snaps, {"ensemble": ens})
    return quality_figures(q, "ensemble", prefix)


#: the compact recipe with pos_weight 1 (issue 14): ``python -m mapexrl.prediction.variant --out
#: weights/predictor_unweighted --pos-weight 1 --threads 1``
UNWEIGHTED_WEIGHTS = DEFAULT_WEIGHTS.parent / "predictor_unweighted"
#: its building-held-out twins (``python -m mapexrl.prediction.held_out --weights
#: weights/predictor_unweighted --held-out-root weights/predictor_unweighted_held_out ...``)
UNWEIGHTED_HELD_OUT_ROOT = DEFAULT_WEIGHTS.parent / "predictor_unweighted_held_out"


def run_unweighted(quick: bool = False) -> dict:
    """Quality of the unweighted variant on the test maps, prefix ``predictor_unweighted``. Not
    timed: it is the main ensemble's network, so its call time is ``predictor_ensemble_call_ms``."""
    if not (UNWEIGHTED_WEIGHTS / "manifest.json").exists():
        print(f"(no ensemble in {UNWEIGHTED_WEIGHTS}: skipped)")
        return {}
    return test_quality(EnsemblePredictor(UNWEIGHTED_WEIGHTS, device="cpu", threads=2),
                        "predictor_unweighted", quick)


def run_unweighted_held_out(quick: bool = False) -> dict:
    """The building-held-out quality of the unweighted variant, prefix
    ``predictor_unweighted_held_out``."""
    return run_held_out(quick, root=UNWEIGHTED_HELD_OUT_ROOT, prefix="predictor_unweighted_held_out")
