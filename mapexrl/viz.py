"""Figures of maps. Drawing lives here, never inside the simulator or the kernels."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .grid import FREE, OCCUPIED, UNKNOWN  # noqa: E402
from .maps import Map  # noqa: E402


def map_image(m: Map) -> np.ndarray:
    """RGB float image of a map: walls black, rooms light blue, other free space white."""
    img = np.ones(m.shape + (3,), dtype=np.float32)
    img[m.rooms] = (0.85, 0.92, 1.0)
    img[m.ground_truth] = (0.0, 0.0, 0.0)
    return img


def observed_image(observed: np.ndarray) -> np.ndarray:
    """RGB image of an observed map: free white, unknown grey, occupied black."""
    img = np.empty(observed.shape + (3,), dtype=np.float32)
    img[observed == FREE] = 1.0
    img[observed == UNKNOWN] = 0.6
    img[observed == OCCUPIED] = 0.0
    return img


def draw_map(ax, m: Map, title: str | None = None, scale_bar_m: float = 10.0) -> None:
    """One map on ``ax`` with extent in metres and a scale bar."""
    h, w = m.size_m
    ax.imshow(map_image(m), extent=(0, w, h, 0), interpolation="nearest")
    ax.plot([1, 1 + scale_bar_m], [h - 1, h - 1], color="crimson", lw=2)
    ax.text(1 + scale_bar_m / 2, h - 1.5, f"{scale_bar_m:g} m", color="crimson", ha="center",
            va="bottom", fontsize=7)
    ax.set_title(title if title is not None else m.map_id, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def _grid_figure(items: Sequence[tuple[Map, str]], ncols: int, width_in: float = 14.0):
    nrows = int(np.ceil(len(items) / ncols))
    # row height follows the widest aspect in the row
    aspects = [m.shape[0] / m.shape[1] for m, _ in items]
    row_h = [max(aspects[i * ncols:(i + 1) * ncols]) * width_in / ncols + 0.4 for i in range(nrows)]
    fig, axes = plt.subplots(nrows, ncols, figsize=(width_in, sum(row_h)),
                             gridspec_kw={"height_ratios": row_h}, squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (m, title) in zip(axes.ravel(), items):
        ax.axis("on")
        draw_map(ax, m, title)
    fig.tight_layout()
    return fig


def save(fig, path: str | Path, dpi: int = 130) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def draw_test_maps(test_maps: Sequence[Map], path: str | Path) -> Path:
    """The paper's Fig. 3: the test maps with their paper names and sizes."""
    items = [(m, f"{m.paper_name or m.map_id} ({m.map_id}), {m.size_m[0]:.0f} x {m.size_m[1]:.0f} m")
             for m in test_maps]
    return save(_grid_figure(items, ncols=2), path)


def draw_maps(maps_: Sequence[Map], path: str | Path, labels: dict[str, str] | None = None,
              ncols: int = 3) -> Path:
    """A grid of maps, titled with their id and an optional label (e.g. the split)."""
    labels = labels or {}
    items = [(m, f"{m.map_id} {labels.get(m.map_id, '')}".strip()) for m in maps_]
    return save(_grid_figure(items, ncols=ncols), path)


def draw_gallery(real: Sequence[Map], generated: Sequence[Map], path: str | Path) -> Path:
    """Generated floor plans (left column) next to real ones (right column)."""
    n = max(len(real), len(generated))
    items: list[tuple[Map, str]] = []
    for i in range(n):
        for group, name in ((generated, "generated"), (real, "KTH")):
            if i < len(group):
                m = group[i]
                items.append((m, f"{name}: {m.map_id}, {m.size_m[0]:.0f} x {m.size_m[1]:.0f} m"))
    return save(_grid_figure(items, ncols=2 if real and generated else 1), path)


def draw_episode(ax, observed: np.ndarray, trajectory=None, frontiers=None, goals=None,
                 title: str | None = None, resolution_m: float = 0.1) -> None:
    """Observed map with the robot's path (blue line; red dot = start, blue triangle = robot now),
    frontier centres (orange dots) and goals (red x)."""
    h, w = observed.shape[0] * resolution_m, observed.shape[1] * resolution_m
    ax.imshow(observed_image(observed), extent=(0, w, h, 0), interpolation="nearest")
    if trajectory is not None and len(trajectory):
        t = (np.asarray(trajectory, dtype=float) + 0.5) * resolution_m
        ax.plot(t[:, 1], t[:, 0], color="tab:blue", lw=1.2)
        ax.plot(t[0, 1], t[0, 0], "o", color="red", ms=5)  # start
        ax.plot(t[-1, 1], t[-1, 0], "^", color="tab:blue", mec="k", ms=7)  # robot now
    if frontiers is not None and len(frontiers):
        f = (np.asarray(frontiers, dtype=float) + 0.5) * resolution_m
        ax.plot(f[:, 1], f[:, 0], "o", color="orange", ms=4, mec="k", mew=0.4)
    if goals is not None and len(goals):
        g = (np.asarray(goals, dtype=float) + 0.5) * resolution_m
        ax.plot(g[:, 1], g[:, 0], "x", color="red", ms=4)
    if title:
        ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


# --- evaluation figures ---------------------------------------------------------------------
METHOD_COLOURS = {"mapexrl": "tab:red", "mapex": "tab:blue", "no_pred": "tab:orange",
                  "random": "tab:green", "nearest": "tab:purple", "motion_primitive": "tab:brown"}


def iou_at_distance(iou_curve: np.ndarray, grid_m: np.ndarray) -> np.ndarray:
    """IoU of one episode at each distance of ``grid_m``: the latest evaluation at or before
    that distance (the IoU stays at its final value once the episode has ended; before the first
    evaluation it is the first one)."""
    c = np.asarray(iou_curve, dtype=np.float64).reshape(-1, 3)
    if not len(c):
        return np.full(len(grid_m), np.nan)
    idx = np.searchsorted(c[:, 1], grid_m, side="right") - 1
    return c[np.clip(idx, 0, len(c) - 1), 2]


def iou_distance_table(rows, load_episode, grid_m: np.ndarray):
    """Mean IoU over the starts, per (method, map) and distance: a DataFrame indexed by distance
    with a (method, map) column MultiIndex. ``load_episode(key)`` returns an episode's arrays."""
    import pandas as pd
    cols = {}
    for (method, map_id), g in rows.groupby(["method", "map"], sort=False):
        curves = [iou_at_distance(load_episode(k)["iou_curve"], grid_m) for k in g["key"]]
        cols[(method, map_id)] = np.nanmean(np.stack(curves), axis=0)
    df = pd.DataFrame(cols, index=pd.Index(grid_m, name="distance_m"))
    df.columns = pd.MultiIndex.from_tuples(df.columns, names=["method", "map"])
    return df


def draw_iou_vs_distance(table, path: str | Path, labels: dict[str, str] | None = None,
                         names: dict[str, str] | None = None) -> Path:
    """One panel per map: mean IoU against distance travelled, one line per method."""
    labels, names = labels or {}, names or {}
    maps_ = list(dict.fromkeys(table.columns.get_level_values("map")))
    # panels in the order of ``labels`` (e.g. Map 1..5), maps it does not name after them
    order = {m: i for i, m in enumerate(labels)}
    maps_.sort(key=lambda m: (order.get(m, len(order)), m))
    ncols = min(3, len(maps_))
    nrows = int(np.ceil(len(maps_) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
    for ax in axes.ravel()[len(maps_):]:
        ax.axis("off")
    for ax, map_id in zip(axes.ravel(), maps_):
        for method in dict.fromkeys(table.columns.get_level_values("method")):
            if (method, map_id) in table.columns:
                ax.plot(table.index, table[(method, map_id)], color=METHOD_COLOURS.get(method),
                        label=names.get(method, method), lw=1.4)
        ax.set_title(labels.get(map_id, map_id), fontsize=9)
        ax.set_xlabel("distance travelled (m)")
        ax.set_ylabel("IoU (mean over starts)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes.ravel()[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return save(fig, path)


def draw_trajectories(m: Map, items: Sequence[tuple[str, np.ndarray]], path: str | Path,
                      ncols: int = 3, colours: Sequence[str] | None = None) -> Path:
    """One panel per (title, trajectory) on the ground-truth map (the paper's Figs. 4 and 6);
    the red dot marks the start. With ``ncols=1`` and ``colours``, all on one panel instead."""
    h, w = m.size_m
    overlay = colours is not None
    if not items:  # nothing to draw: the map alone, saying so
        fig, ax = plt.subplots(figsize=(6.0, 6.0 * h / w + 0.5))
        draw_map(ax, m, "no trajectories to show")
        return save(fig, path)
    n = 1 if overlay else len(items)
    ncols = min(ncols, n)
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.0 * ncols, 5.0 * ncols * h / w * nrows / ncols
                                                    + 0.5 * nrows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for i, (title, traj) in enumerate(items):
        ax = axes.ravel()[0 if overlay else i]
        if overlay and i == 0 or not overlay:
            draw_map(ax, m, "" if overlay else title)
        t = (np.asarray(traj, dtype=float).reshape(-1, 2) + 0.5) * m.resolution_m
        ax.plot(t[:, 1], t[:, 0], color=colours[i] if overlay else "tab:blue", lw=1.3,
                label=title if overlay else None)
        ax.plot(t[0, 1], t[0, 0], "o", color="red", ms=6, zorder=5)
    if overlay:
        axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save(fig, path)


def draw_training_log(log, path: str | Path, title: str, reward_label: str,
                      decisions: bool = True) -> Path:
    """Training curves from a run's logged scalars (:func:`mapexrl.rl.logs.training_log`): the
    mean episode reward (last 100 episodes), one line per invocation with a dotted line where a
    run resumed, and the entropy coefficient (SAC) or loss (PPO) beside it. ``decisions``: the
    steps are frontier decisions (SAC) rather than moves."""
    rew = log[log.tag == "rollout/ep_rew_mean"]
    second = next((t for t in ("train/ent_coef", "train/entropy_loss") if (log.tag == t).any()), None)
    fig, axes = plt.subplots(1, 2 if second else 1, figsize=(10 if second else 6, 3.5), squeeze=False)
    ax = axes[0, 0]
    for k, g in rew.groupby("invocation"):
        ax.plot(g.step, g.value, "-", lw=1.5, color="C0",
                label="mean episode reward (last 100)" if k == 0 else None)
    for s0 in rew.groupby("invocation").step.min().iloc[1:]:
        ax.axvline(s0, color="0.6", ls=":", lw=1)
    ax.set_xlabel("environment steps" + (" (decisions)" if decisions else ""))
    ax.set_ylabel(reward_label)
    n = rew.invocation.nunique()
    ax.set_title(title + (f" ({n} invocations: dotted = resumed)" if n > 1 else ""), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if second:
        g = log[log.tag == second]
        axes[0, 1].plot(g.step, g.value, color="C1")
        axes[0, 1].set_xlabel("environment steps")
        axes[0, 1].set_title(second, fontsize=9)
        axes[0, 1].grid(alpha=0.3)
    return save(fig, path)


def trajectory_items(rows, map_id: str, start_index: int, methods, load_episode,
                     names: dict[str, str]) -> list[tuple[str, np.ndarray]]:
    """(title, trajectory) of each of ``methods`` from one start of one map, for
    :func:`draw_trajectories`; ``rows`` need the columns method, map, start_index, key, reward
    and final_iou, ``load_episode(key)`` returns an episode's arrays."""
    items = []
    for method in methods:
        r = rows[(rows.method == method) & (rows["map"] == map_id) & (rows.start_index == start_index)]
        if len(r):
            r = r.iloc[0]
            items.append((f"{names.get(method, method)}: reward {r.reward:.0f}, IoU {r.final_iou:.2f}",
                          load_episode(r.key)["trajectory"]))
    return items
