"""The figure of results/diagnostics/README.md: reward minus MapEx's, paired over the same starts
(mean and 95 % t interval), on the training maps and on the test maps, for MapExRL (final and
two checkpoints), No-Pred, and fixed rules on each policy's slot set (hatched: Random, and the rules
of tools/diagnostic_planners.py).

    python tools/diagnostics_figure.py     # -> figures/diagnostics_mapexrl_vs_mapex.png
"""
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import sys

import pandas as pd

from mapexrl.config import REPO_ROOT
from mapexrl.tables import mean_ci
from mapexrl.viz import save
sys.path.insert(0, str(REPO_ROOT))  # run as a script: make tools/ importable as a package
from tools.diagnostic_planners import SHORT_NAMES  # noqa: E402

R = REPO_ROOT / "results"


def paired(rows: pd.DataFrame, method: str) -> tuple[float, float]:
    w = rows.pivot_table(index=["map", "start_index"], columns="method", values="reward")
    return mean_ci((w[method] - w["mapex"]).dropna())[:2]


train = pd.read_csv(R / "diagnostics" / "train_maps" / "episodes.csv")
for c in (5500, 8000):
    extra = pd.read_csv(R / "diagnostics" / f"train_maps_ckpt{c}" / "episodes.csv")
    train = pd.concat([train, extra.assign(method=f"ckpt{c}")])
train = pd.concat([train, pd.read_csv(R / "diagnostics" / "train_maps_no_pred" / "episodes.csv"),
                   pd.read_csv(R / "diagnostics" / "slot_rules_train" / "episodes.csv").replace({"method": SHORT_NAMES})])
test = pd.read_csv(R / "evaluation" / "ensemble" / "episodes.csv")
test = pd.concat([test, pd.read_csv(R / "diagnostics" / "test_maps_ckpt8000" / "episodes.csv")
                  .assign(method="ckpt8000"),
                  pd.read_csv(R / "diagnostics" / "slot_rules" / "episodes.csv").replace({"method": SHORT_NAMES})])
LEARNED = ("random", "ckpt5500", "ckpt8000", "mapexrl", "prediction_greedy", "no_pred",
           "random_utility", "utility_greedy")
bars = [("training maps", train, m) for m in LEARNED] + \
       [("test maps", test, m) for m in LEARNED if m != "ckpt5500"]
names = {"random": "Random", "ckpt5500": "MapExRL @5 500", "ckpt8000": "MapExRL @8 000",
         "mapexrl": "MapExRL (final)", "no_pred": "No-Pred (final)",
         "prediction_greedy": "best prediction score (slot 0 of MapExRL's set)",
         "random_utility": "Random in No-Pred's set", "utility_greedy": "best utility score (slot 0 of No-Pred's set)",
         "random": "Random in MapExRL's set"}
fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharex=True)
for ax, where, colour in zip(axes, ("training maps", "test maps"), ("C0", "C3")):
    mine = [(rows, m) for w, rows, m in bars if w == where]
    for i, (rows, m) in enumerate(mine):
        mean, ci = paired(rows, m)
        ax.barh(i, mean, xerr=ci, capsize=3, color=colour, alpha=0.8,
                hatch="//" if m in SHORT_NAMES.values() or m == "random" else None)
        ax.text(max(mean + ci, 0) + 5, i, f"{mean:+.0f}", va="center", ha="left", fontsize=7)
    ax.set_yticks(range(len(mine)), [names[m] for _, m in mine], fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0, color="k", lw=0.8)
    ax.set_title(f"{where} ({'27' if where == 'training maps' else '75'} episodes per row)", fontsize=9)
    ax.set_xlabel("reward − MapEx's, paired over the same starts (95 % CI)", fontsize=8)
    ax.grid(alpha=0.3, axis="x")
fig.suptitle("Hatched: fixed rules (no learning) on MapExRL's slot set (by prediction score) or "
             "No-Pred's (by utility score)", fontsize=9)
fig.tight_layout()
print(save(fig, REPO_ROOT / "figures" / "diagnostics_mapexrl_vs_mapex.png"))
