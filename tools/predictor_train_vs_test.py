"""Is the predictor better on the maps the policy was trained on than on the test maps?

MapExRL's observation holds the ensemble's prediction. The ensemble was trained on the same nine
KTH maps the SAC policy is trained on, so during SAC training it may predict far better than it
does on the test maps, and the policy may learn to trust predictions that do not hold at test time.
No-Pred, which never sees a prediction, would not have that gap. This tool measures it with the
quality protocol of ``mapexrl.prediction.quality`` (Nearest and Random snapshots at 20/40/60/80 %
coverage, 3 starts per map):

* the main ensemble on the test maps and on the training maps;
* on the five training floors of building 50052748, the main ensemble beside the ensemble that
  never saw a floor of that building (``weights/predictor_held_out/50052748``): what an honest
  prediction would look like there.

    python tools/predictor_train_vs_test.py   # -> results/diagnostics/predictor_train_vs_test.{md,csv}
"""
import sys
import time

import pandas as pd

from mapexrl import evaluation
from mapexrl.config import REPO_ROOT
from mapexrl.maps import building_of
from mapexrl.prediction import quality
from mapexrl.prediction.ensemble import EnsemblePredictor
from mapexrl.prediction.held_out import HELD_OUT_ROOT
from mapexrl.sources import maps_for
from mapexrl.tables import df_to_markdown

BUILDING = "50052748"
out = REPO_ROOT / "results" / "diagnostics"
t0 = time.perf_counter()
main = EnsemblePredictor()
rows = []
for split in ("test", "train"):
    ms = maps_for(split).maps
    snaps = quality.test_snapshots(ms, evaluation.load_eval_starts(ms), n_starts=3)
    preds = {"ensemble": main}
    q = quality.evaluate_quality(ms, snaps, preds).assign(split=split)
    if split == "train":
        held = [m for m in ms if building_of(m.map_id) == BUILDING]
        hs = [s for s in snaps if building_of(s["map"]) == BUILDING]
        qh = quality.evaluate_quality(held, hs, {"ensemble_held_out": EnsemblePredictor(
            HELD_OUT_ROOT / BUILDING)})
        qh = qh[qh["method"] == "ensemble_held_out"].assign(split=f"train, building {BUILDING}")
        q = pd.concat([q, qh, q[q["map"].map(building_of) == BUILDING].assign(
            split=f"train, building {BUILDING}")])
    rows.append(q)
    print(split, len(snaps), "snapshots", f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
q = pd.concat(rows, ignore_index=True)
q.to_csv(out / "predictor_train_vs_test.csv", index=False)
obs = q[q["method"] == "observed"].groupby(["split", "level"])["iou"].mean()
pred = q[q["method"].str.startswith("ensemble")]
gain = pred.groupby(["split", "method", "level"]).agg(iou=("iou", "mean"), auroc=("auroc", "mean"),
                                                       n=("iou", "size")).reset_index()
gain["gain_over_observed"] = [r.iou - obs[(r.split, r.level)] for r in gain.itertuples()]
table = gain.pivot_table(index=["split", "method"], columns="level",
                         values="gain_over_observed", sort=False)
table.columns = [f"IoU gain @ {int(c * 100)} %" for c in table.columns]
table["AUROC"] = gain.groupby(["split", "method"], sort=False)["auroc"].mean()
table["snapshots"] = gain.groupby(["split", "method"], sort=False)["n"].sum()
text = ("# The predictor on the training maps versus the test maps\n\n"
        "Command: `python tools/predictor_train_vs_test.py` (2-core CPU, "
        f"{time.perf_counter() - t0:.0f} s). IoU gain of the binarised ensemble mean over the observed "
        "map alone (the paper's IoU), mean over snapshots; AUROC of the variance for wrong cells.\n\n"
        + df_to_markdown(table.reset_index(), digits=3, index=False) + "\n")
(out / "predictor_train_vs_test.md").write_text(text)
print(text)
