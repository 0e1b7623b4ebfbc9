"""The figure of results/diagnostics/README.md: reward minus MapEx's, paired over the same starts
(mean and 95 % t interval), on the training maps and on the test maps.

    python tools/diagnostics_figure.py     # -> figures/diagnostics_mapexrl_vs_mapex.png
"""
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy import stats

from mapexrl.config import REPO_ROOT
from mapexrl.viz import save

R = REPO_ROOT / "results"


def paired(rows: pd.DataFrame, method: str) -> tuple[float, float]:
    w = rows.pivot_table(index=["map", "start_index"], columns="method", values="reward")
    d = (w[method] - w["mapex"]).dropna()
    return d.mean(), stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))


train = pd.read_csv(R / "diagnostics" / "train_maps" / "episodes.csv")
for c in (5500, 8000):
    extra = pd.read_csv(R / "diagnostics" / f"train_maps_ckpt{c}" / "episodes.csv")
    train = pd.concat([train, extra.assign(method=f"ckpt{c}")])
test = pd.read_csv(R / "evaluation" / "ensemble" / "episodes.csv")
test = pd.concat([test, pd.read_csv(R / "diagnostics" / "test_maps_ckpt8000" / "episodes.csv")
                  .assign(method="ckpt8000")])
bars = [("training maps", train, m) for m in ("random", "ckpt5500", "ckpt8000", "mapexrl")] + \
       [("test maps", test, m) for m in ("random", "ckpt8000", "mapexrl")]
names = {"random": "Random", "ckpt5500": "MapExRL @5 500", "ckpt8000": "MapExRL @8 000",
         "mapexrl": "MapExRL (final)"}
fig, ax = plt.subplots(figsize=(10, 3.6))
for i, (where, rows, m) in enumerate(bars):
    mean, ci = paired(rows, m)
    ax.bar(i, mean, yerr=ci, capsize=4, color="C0" if where == "training maps" else "C3", alpha=0.8)
ax.set_xticks(range(len(bars)), [f"{names[m]}\n{w}" for w, _, m in bars], fontsize=7)
ax.axhline(0, color="k", lw=0.8)
ax.set_ylabel("reward − MapEx's (paired, 95 % CI)")
ax.set_title("Level with MapEx on its training maps, behind it on the test maps", fontsize=9)
ax.grid(alpha=0.3, axis="y")
print(save(fig, REPO_ROOT / "figures" / "diagnostics_mapexrl_vs_mapex.png"))
