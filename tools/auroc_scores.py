"""Could another score, built from the committed ensemble's outputs, meet the AUROC bar? A
diagnostic for docs/deviations.md. On the test snapshots of mapexrl.prediction.quality, among the
unknown cells of the building, the AUROC for "the binarised mean is wrong" of:

* ``var``: the variance across members (what the bar measures);
* smoothings of it on the 0.2 m grid (a 3 x 3 maximum, a Gaussian of 1 cell), the variance of
  the members' logits, the mean probability itself and p(1 - p);
* ``best f(mean, var)``: an optimistic ceiling for any score computed from the mean and the
  variance alone, the error rate of the cell's (mean, variance) bin (40 x 40 quantile bins) fitted
  on the same snapshots it is scored on; ``best f(mean)`` the same from the mean alone (200
  quantile bins).

Also the bar's AUROC with "wrong" judged at the predictor's resolution (against the ground truth
reduced to 0.2 m blocks, ``quality.coarse_oracle``): a 1-cell wall fills only half of the 2 x 2
block that the predictor calls a wall, and the other half counts wrong whatever the variance says.

    python tools/auroc_scores.py      # -> results/predictor/auroc_scores.md  (about 1 min)
"""
from __future__ import annotations

import time

import numpy as np
import pandas as pd
import scipy.ndimage as ndi

from mapexrl import evaluation
from mapexrl.config import REPO_ROOT
from mapexrl.grid import UNKNOWN
from mapexrl.prediction import quality
from mapexrl.prediction.data import to_fine
from mapexrl.prediction.ensemble import EnsemblePredictor
from mapexrl.sources import maps_for
from mapexrl.tables import df_to_markdown


def binned_rate(key: np.ndarray, wrong: np.ndarray) -> np.ndarray:
    """Per cell, the error rate of all cells that share its bin ``key`` (fitted in-sample)."""
    return pd.Series(wrong.astype(float)).groupby(key).transform("mean").to_numpy()


def quantile_bin(x: np.ndarray, n: int) -> np.ndarray:
    return np.digitize(x, np.quantile(x, np.linspace(0, 1, n + 1)[1:-1]))


def main() -> None:
    t0 = time.perf_counter()
    test = maps_for("test").maps
    by_id = {m.map_id: m for m in test}
    snaps = quality.test_snapshots(test, evaluation.load_eval_starts(test), n_starts=3)
    ens = EnsemblePredictor(threads=2)
    rows, cells = [], []
    for s in snaps:
        m = by_id[s["map"]]
        obs = s["observed"]
        P = ens.coarse_probabilities(obs).numpy().astype(np.float64)
        mean, var = P.mean(0), P.var(0)
        q = np.clip(P, 1e-4, 1 - 1e-4)
        scores = {"var": var, "var, 3x3 max": ndi.maximum_filter(var, 3),
                  "var, Gaussian 1 cell": ndi.gaussian_filter(var, 1),
                  "logit var": np.log(q / (1 - q)).var(0), "mean p": mean, "p(1 - p)": mean * (1 - mean)}
        unknown = (obs == UNKNOWN) & m.building_mask
        walls = to_fine(mean, m.shape) >= 0.5
        wrong = (walls != m.ground_truth)[unknown]
        row = {"level": s["level"]}
        row.update({k: quality.auroc(to_fine(v, m.shape)[unknown], wrong) for k, v in scores.items()})
        row["var, wrong at 0.2 m"] = quality.auroc(to_fine(var, m.shape)[unknown],
                                                   (walls != quality.coarse_oracle(m))[unknown])
        rows.append(row)
        cells.append((to_fine(mean, m.shape)[unknown], to_fine(var, m.shape)[unknown], wrong))
    # the optimistic ceiling: in-sample error rate per (mean, var) quantile bin
    mb, vb, wb = (np.concatenate(c) for c in zip(*cells))
    rate_mean = binned_rate(quantile_bin(mb, 200), wb)
    rate = binned_rate(quantile_bin(mb, 40) * 100 + quantile_bin(vb, 40), wb)
    off = 0
    for row, (mm, _, ww) in zip(rows, cells):
        sl = slice(off, off + len(mm))
        row["best f(mean)"] = quality.auroc(rate_mean[sl], ww)
        row["best f(mean, var)"] = quality.auroc(rate[sl], ww)
        off += len(mm)
    df = pd.DataFrame(rows)
    table = df.groupby("level").mean().T
    table.columns = [f"{c:.0%}" for c in table.columns]
    table["all"] = df.drop(columns="level").mean()
    text = (f"Command: `python tools/auroc_scores.py` (2-core CPU, {time.perf_counter() - t0:.0f} s). "
            f"AUROC for the unknown building cells where the committed ensemble's binarised mean is "
            f"wrong, by coverage level, means over {len(snaps)} test snapshots. Scores are defined "
            "in the tool's docstring; `best f(...)` are fitted in-sample (optimistic "
            "ceilings).\n\n" + df_to_markdown(table) + "\n")
    (REPO_ROOT / "results" / "predictor" / "auroc_scores.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
