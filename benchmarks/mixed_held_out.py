"""A mixed ensemble, compact U-Net and FFC members averaged, measured building-held-out (issue 14,
session 22): members that differ in kind, as issue 14 item 3 asks, from twins that exist already.

For each building, the mixture of the compact twin (``weights/predictor_held_out/<b>``, three
members) and the FFC twin (``weights/predictor_ffc_held_out/<b>``, one member), with weight
``--w-ffc`` on the FFC mean (default 0.5: the two kinds equal, fixed before any run). Its mean
is the weighted mean of the two means; its variance the mixture's (the weighted second moment
minus the squared mean).

1. Its ridge threshold is chosen on validation, as ``mapexrl.prediction.calibrate --rule ridge``
   chooses the committed ones: the nine KTH training maps, each predicted by its building's
   mixed twin, the highest mean IoU over 20 / 40 / 60 / 80 % coverage.
2. At that threshold, the quality protocol on the test maps (``benchmarks.predictor``'s
   held-out figures: each test map by its building's mixed twin), beside the compact and FFC
   twins at their own committed thresholds on the same snapshots.

    OMP_NUM_THREADS=1 python -m benchmarks.mixed_held_out [--w-ffc 0.5] [--out DIR]

Writes ``DIR/calibration.csv`` (kept: a rerun after an interruption starts from it), ``DIR/quality.csv`` and ``DIR/mixed_held_out.md`` (default
``results/predictor/mixed_held_out``) and prints both tables. Nothing is chosen on the test maps.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from mapexrl.artifacts import atomic_write_text
from mapexrl.predictors import Predictor

COMPACT = Path("weights/predictor_held_out")
FFC = Path("weights/predictor_ffc_held_out")
DEFAULT_OUT = Path("results/predictor/mixed_held_out")
RIDGE_GRID = tuple(np.round(np.arange(0.05, 0.5001, 0.05), 2))


class MixedPredictor(Predictor):
    """The weighted mixture of predictors (module docstring); ridge walls at ``threshold``."""

    name = "mixed"
    wall_rule = "ridge"

    def __init__(self, parts: list[Predictor], weights: list[float], threshold: float = 0.15):
        if len(parts) != len(weights) or not np.isclose(sum(weights), 1.0) or min(weights) < 0:
            raise ValueError(f"mixture weights {weights}: expected one per predictor, >= 0, sum 1")
        self.parts, self.weights, self.wall_threshold = parts, [float(w) for w in weights], threshold

    def predict(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = np.zeros(observed.shape, np.float64)
        second = np.zeros(observed.shape, np.float64)
        for p, w in zip(self.parts, self.weights):
            mu, var = p.predict(observed)
            mean += w * mu
            second += w * (var + np.square(mu, dtype=np.float64))
        var = np.maximum(second - mean ** 2, 0.0)
        return mean.astype(np.float32), var.astype(np.float32)


def twins(building: str, w_ffc: float) -> dict[str, Predictor]:
    """The compact, FFC and mixed twins of a building (torch on one thread)."""
    from mapexrl.prediction.ensemble import EnsemblePredictor
    for root in (COMPACT, FFC):
        if not (root / building / "manifest.json").exists():
            raise SystemExit(f"{root / building}: no building-held-out ensemble (manifest.json "
                             f"missing); see docs/predictor.md")
    c = EnsemblePredictor(COMPACT / building, device="cpu", threads=1)
    f = EnsemblePredictor(FFC / building, device="cpu", threads=1)
    return {"compact": c, "ffc": f, "mixed": MixedPredictor([c, f], [1.0 - w_ffc, w_ffc])}


def calibrate(w_ffc: float) -> tuple[pd.DataFrame, float]:
    from mapexrl.maps import building_of
    from mapexrl.planning_value import parse_maps
    from mapexrl.prediction.calibrate import choose, sweep
    cache: dict = {}

    def mixed_for(m):
        b = building_of(m.map_id)
        if b not in cache:
            cache[b] = twins(b, w_ffc)["mixed"]
        return cache[b]
    df = sweep(parse_maps("train"), mixed_for, thresholds=RIDGE_GRID, rule="ridge")
    return df, choose(df)


def test_quality(w_ffc: float, threshold: float) -> pd.DataFrame:
    from .predictor import held_out_quality

    def predictors_of(b):
        preds = twins(b, w_ffc)
        preds["mixed"].wall_threshold = threshold
        return preds
    return held_out_quality(predictors_of)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mixed_held_out",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--w-ffc", type=float, default=0.5, help="weight of the FFC mean (0..1)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    a = ap.parse_args(argv)
    if not 0.0 <= a.w_ffc <= 1.0:
        ap.error(f"--w-ffc {a.w_ffc}: expected a weight in [0, 1]")
    import torch
    torch.set_num_threads(2)
    from mapexrl.prediction.calibrate import table
    from mapexrl.tables import df_to_markdown
    a.out.mkdir(parents=True, exist_ok=True)
    cal_path = a.out / "calibration.csv"
    if cal_path.exists():   # a finished validation sweep of an interrupted run
        from mapexrl.prediction.calibrate import choose
        cal = pd.read_csv(cal_path)
        chosen = choose(cal)
    else:
        cal, chosen = calibrate(a.w_ffc)
        cal.to_csv(cal_path, index=False)
    q = test_quality(a.w_ffc, chosen)
    q.to_csv(a.out / "quality.csv", index=False)
    qt = q.pivot_table(index="method", columns="level", values="iou", aggfunc="mean")
    ct = table(cal)
    command = "OMP_NUM_THREADS=1 python -m benchmarks.mixed_held_out " + " ".join(argv)
    md = ["# Mixed ensemble (compact + FFC), building held out", "",
          f"Command: `{command.strip()}`; FFC weight {a.w_ffc}. Module docstring of "
          "`benchmarks/mixed_held_out.py` for the protocol.", "",
          f"## Validation (training maps, building-held-out mixed twins): ridge threshold, "
          f"chosen {chosen:.2f}", "", df_to_markdown(ct, digits=4), "",
          "## Test maps, building held out (compact and FFC at their committed thresholds)", "",
          df_to_markdown(qt, digits=4), ""]
    atomic_write_text(a.out / "mixed_held_out.md", "\n".join(md))
    print(ct.round(4).to_string())
    print("chosen ridge threshold:", chosen)
    print(qt.round(4).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
