"""Predictor quality on the test maps: IoU versus coverage and the variance's AUROC.

Snapshots: Nearest-Frontier and Random episodes (observed-only predictor) from the first starts of
the fixed evaluation starts of each test map; from each episode the observed map at the first
decision at or past each coverage level (20 / 40 / 60 / 80 %). Each snapshot is scored with the
paper's IoU for

* ``observed``: the observed map alone (unknown = free);
* ``thicken``: a non-learned baseline, observed walls thickened into unknown space by 4 cells
  (a 9 x 9 square dilation restricted to unknown cells);
* each ensemble given (its mean, binarised at its wall threshold: 0.5, or the calibrated one
  of its manifest, :mod:`.calibrate`);
* ``coarse_oracle``: the ground truth reduced to the predictor's 0.2 m grid and repeated back, the
  ceiling that the coarse inference resolution leaves.

AUROC: among the unknown cells of the building, how well the ensemble variance ranks the cells where
the binarised mean is wrong above those where it is right (Mann-Whitney U, ties counted half).
``auroc`` counts a cell wrong when it differs from the ground truth; ``auroc_tol`` forgives what
the IoU metric forgives: a predicted wall within the metric's dilation (50 cm) of a true wall, and
a true wall within it of a predicted one, count as right.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pandas as pd
from scipy import stats
from ..progress import tqdm

from ..config import NEVER, Config, EpisodeConfig
from ..grid import OCCUPIED, UNKNOWN
from ..maps import Map
from ..metrics import IoUMetric, coverage, dilate
from ..planners import RULES, run_episode
from ..predictors import ObservedOnlyPredictor
from ..simulator import Simulator
from .data import block_count, to_fine

LEVELS = (0.2, 0.4, 0.6, 0.8)


def test_snapshots(maps_: Sequence[Map], starts: dict, n_starts: int = 3,
                   planners=("nearest", "random"), levels=LEVELS, progress: bool = True) -> list[dict]:
    """Observed maps at the coverage levels (see module docstring); ``progress``: a progress bar
    over the episodes (one per map, start and planner)."""
    out = []
    cfg = Config(episode=EpisodeConfig(iou_stop=NEVER))
    bar = tqdm(total=sum(min(n_starts, len(starts[m.map_id])) for m in maps_) * len(planners),
               desc="test snapshots: episodes", disable=not progress, unit="episode")
    for m in maps_:
        sim = Simulator(m, ObservedOnlyPredictor(), cfg)
        for i, start in enumerate(np.asarray(starts[m.map_id])[:n_starts]):
            for planner in planners:
                todo = list(levels)

                def hook(s, d, todo=todo, i=i, planner=planner):
                    cov = coverage(s.observed, m.valid_space)
                    while todo and cov >= todo[0]:
                        out.append({"map": m.map_id, "start_index": i, "planner": planner,
                                    "level": todo.pop(0), "coverage": cov,
                                    "observed": s.observed.copy()})

                run_episode(sim, RULES[planner](), start, seed=i, on_decision=hook)
                bar.update()
    bar.close()
    return out


def thicken_prediction(observed: np.ndarray, cells: int = 4) -> np.ndarray:
    """bool: observed walls grown by ``cells`` into unknown space."""
    occ = observed == OCCUPIED
    return occ | (dilate(occ, 2 * cells + 1) & (observed == UNKNOWN))


def coarse_oracle(m: Map) -> np.ndarray:
    """bool: the ground truth at the predictor's resolution, repeated to simulator cells."""
    return to_fine(block_count(m.ground_truth) > 0, m.shape)


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for ``positive`` (Mann-Whitney, average ranks)."""
    pos = positive.astype(bool)
    n1, n0 = int(pos.sum()), int((~pos).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    ranks = stats.rankdata(scores)
    return float((ranks[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def evaluate_quality(maps_: Sequence[Map], snapshots: list[dict], predictors: dict,
                     progress: bool = True) -> pd.DataFrame:
    """One row per (snapshot, method): IoU, and for predictors with variance the AUROC;
    ``progress``: a progress bar over the snapshots."""
    by_id = {m.map_id: m for m in maps_}
    metrics = {m.map_id: IoUMetric(m.ground_truth, m.valid_space) for m in maps_}
    oracle = {m.map_id: coarse_oracle(m) for m in maps_}
    rows = []
    for snap in tqdm(snapshots, desc="test snapshots: scoring", disable=not progress, unit="snapshot"):
        m = by_id[snap["map"]]
        obs = snap["observed"]
        metric = metrics[m.map_id]
        base = {k: snap[k] for k in ("map", "start_index", "planner", "level", "coverage")}
        rows.append({**base, "method": "observed", "iou": metric(obs == OCCUPIED, obs)})
        rows.append({**base, "method": "thicken", "iou": metric(thicken_prediction(obs), obs)})
        rows.append({**base, "method": "coarse_oracle", "iou": metric(oracle[m.map_id], obs)})
        unknown = (obs == UNKNOWN) & m.building_mask
        size = metric.cfg.dilation_cells
        for name, pred in predictors.items():
            mean, var = pred.predict(obs)
            walls = pred.walls(mean)
            wrong = walls != m.ground_truth
            wrong_tol = ((walls & ~metric.ground_truth_dilated)
                         | (m.ground_truth & ~dilate(walls, size)))
            rows.append({**base, "method": name, "iou": metric(walls, obs),
                         "auroc": auroc(var[unknown], wrong[unknown]),
                         "auroc_tol": auroc(var[unknown], wrong_tol[unknown])})
    return pd.DataFrame(rows)


def quality_table(df: pd.DataFrame) -> pd.DataFrame:
    """Mean IoU per method and coverage level, the gains over observed-only and thickening, and
    the mean AUROC."""
    piv = df.pivot_table(index="level", columns="method", values="iou", aggfunc="mean")
    out = piv.copy()
    for col in piv.columns:
        if col not in ("observed", "thicken", "coarse_oracle"):
            out[f"{col} - observed"] = piv[col] - piv["observed"]
            out[f"{col} - thicken"] = piv[col] - piv["thicken"]
    if "auroc" in df:
        au = df.dropna(subset=["auroc"]).pivot_table(index="level", columns="method",
                                                     values="auroc", aggfunc="mean")
        for col in au.columns:
            out[f"{col} AUROC"] = au[col]
    if "auroc_tol" in df:
        au = df.dropna(subset=["auroc_tol"]).pivot_table(index="level", columns="method",
                                                         values="auroc_tol", aggfunc="mean")
        for col in au.columns:
            out[f"{col} AUROC (50 cm)"] = au[col]
    return out
