"""Figures of the predictor: loss curves, quality versus coverage, a gallery on test maps."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..tables import mean_ci  # noqa: E402
from ..viz import observed_image, save  # noqa: E402

LABELS = {"observed": "observed only", "thicken": "thicken walls by 4 cells",
          "coarse_oracle": "ground truth at 0.2 m (resolution ceiling)", "ensemble": "ensemble",
          "ensemble_held_out": "ensemble, building held out"}


def loss_curves(weights_dir: str | Path, path: str | Path, title: str = "") -> Path:
    weights_dir = Path(weights_dir)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for log in sorted(weights_dir.glob("member_*/train_log.csv")):
        df = pd.read_csv(log)
        ax.plot(df.step, df.loss, label=log.parent.name)
    ax.set_xlabel("step")
    ax.set_ylabel("masked BCE loss")
    ax.set_yscale("log")
    ax.set_title(title or f"predictor training ({weights_dir.name})", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)


def quality_curves(df: pd.DataFrame, path: str | Path) -> Path:
    """Mean IoU (and 95 % CI over snapshots) versus coverage level, one line per method."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for method, g in df.groupby("method"):
        levels = sorted(g.level.unique())
        stats_ = [mean_ci(g[g.level == lv].iou) for lv in levels]
        mean = np.array([s[0] for s in stats_])
        ci = np.nan_to_num(np.array([s[1] for s in stats_]))
        ls = ":" if method == "coarse_oracle" else "-"
        ax.plot(np.array(levels) * 100, mean, ls, marker="o", label=LABELS.get(method, method))
        ax.fill_between(np.array(levels) * 100, mean - ci, mean + ci, alpha=0.15)
    ax.set_xlabel("coverage of the snapshot (%)")
    ax.set_ylabel("predicted-map IoU")
    ax.set_title("map prediction on the test maps", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, path)


def gallery(items: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
            path: str | Path) -> Path:
    """Rows of (title, observed, mean, variance, ground truth)."""
    n = len(items)
    heights = [it[1].shape[0] / it[1].shape[1] * 4 + 0.4 for it in items]
    fig, axes = plt.subplots(n, 4, figsize=(16, sum(heights)), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    for row, (title, obs, mean, var, gt) in zip(axes, items):
        row[0].imshow(observed_image(obs), interpolation="nearest")
        row[0].set_title(f"{title}: observed", fontsize=8)
        row[1].imshow(1 - mean, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        row[1].set_title("predicted mean", fontsize=8)
        row[2].imshow(var, cmap="magma", vmin=0, vmax=max(float(var.max()), 1e-6),
                      interpolation="nearest")
        row[2].set_title("variance", fontsize=8)
        row[3].imshow(~gt, cmap="gray", interpolation="nearest")
        row[3].set_title("ground truth", fontsize=8)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    return save(fig, path)


def snapshot_gallery(maps_, snaps: list[dict], predictor, path: str | Path,
                     level: float = 0.4) -> Path:
    """:func:`gallery` of the first snapshot at coverage ``level`` of each map in ``maps_``
    (snapshots of :func:`mapexrl.prediction.quality.test_snapshots`), predicted by ``predictor``."""
    items = []
    for m in maps_:
        s = [x for x in snaps if x["map"] == m.map_id and x["level"] == level][:1]
        if s:
            mean, var = predictor.predict(s[0]["observed"])
            items.append((f"{m.paper_name or m.map_id} at {100 * s[0]['coverage']:.0f} %",
                          s[0]["observed"], mean, var, m.ground_truth))
    return gallery(items, path)
