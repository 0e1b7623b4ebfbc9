"""Paired reward differences: two methods on the same (map, start), mean and 95 % t interval."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from ..tables import mean_ci
from ..viz import save

#: the ``--methods`` spelling of the rule planners in episodes run before they were library rules
LEGACY_NAMES = {"tools.diagnostic_planners:UtilityGreedy": "utility_greedy",
                "tools.diagnostic_planners:PredictionGreedy": "prediction_greedy",
                "tools.diagnostic_planners:RandomUtilityTopN": "random_utility_top_n"}

#: the differences of results/diagnostics/paired.md: (a, b) for a - b
PAIRS = [(m, "mapex") for m in ("prediction_greedy", "mapexrl", "random", "utility_greedy",
                                "no_pred", "random_utility_top_n")] + \
        [("no_pred", "mapexrl"), ("random_utility_top_n", "random"),
         ("mapexrl", "prediction_greedy"), ("no_pred", "utility_greedy"),
         # the successors (issue 15's bars): against the best fixed rule, MapEx, the paper's
         # MapExRL, and each other (predictions help)
         ("mapexrl_plus", "utility_greedy"), ("mapexrl_plus", "mapex"), ("mapexrl_plus", "mapexrl"),
         ("mapexrl_plus", "no_pred_plus"), ("no_pred_plus", "utility_greedy"),
         ("no_pred_plus", "no_pred"),
         # the lookahead rules and policies: against the rule, MapEx, their teacher, each other
         ("lookahead_optimistic_1", "utility_greedy"), ("lookahead_predicted_1", "utility_greedy"),
         ("lookahead_predicted_1", "lookahead_optimistic_1"),
         ("mapexrl_plus_lookahead", "utility_greedy"), ("mapexrl_plus_lookahead", "mapex"),
         ("mapexrl_plus_lookahead", "lookahead_optimistic_1"),
         ("mapexrl_plus_lookahead", "no_pred_plus_lookahead"),
         ("no_pred_plus_lookahead", "utility_greedy"),
         ("no_pred_plus_lookahead", "lookahead_optimistic_1")]

#: the bars of the figure, by method (rows absent from the episodes are left out)
FIGURE_NAMES = {"random": "Random in MapExRL's set", "ckpt5500": "MapExRL @5 500",
                "ckpt8000": "MapExRL @8 000", "mapexrl": "MapExRL (final)",
                "prediction_greedy": "best prediction score (slot 0 of MapExRL's set)",
                "no_pred": "No-Pred (final)", "random_utility_top_n": "Random in No-Pred's set",
                "utility_greedy": "best utility score (slot 0 of No-Pred's set)",
                "mapexrl_plus": "MapExRL+ (successor)", "no_pred_plus": "No-Pred+ (successor)",
                "lookahead_optimistic_1": "lookahead, optimistic (rule)",
                "mapexrl_plus_lookahead": "MapExRL+ (lookahead)",
                "no_pred_plus_lookahead": "No-Pred+ (lookahead)"}
#: fixed rules (hatched in the figure)
RULES = ("random", "prediction_greedy", "random_utility_top_n", "utility_greedy",
         "lookahead_optimistic_1")


def load_episodes(folders, relabel: dict | None = None) -> pd.DataFrame:
    """The rows of those evaluation folders (``episodes.csv``) that exist, rule names made
    current; ``relabel``: folder -> method name for all its rows (e.g. a checkpoint's)."""
    relabel = {Path(k): v for k, v in (relabel or {}).items()}
    parts = []
    for f in map(Path, folders):
        if not (f / "episodes.csv").exists():
            continue
        df = pd.read_csv(f / "episodes.csv", dtype={"map": str})
        if f in relabel:
            df = df.assign(method=relabel[f])
        parts.append(df.replace({"method": LEGACY_NAMES}))
    if not parts:
        return pd.DataFrame(columns=["method", "map", "start_index", "reward"])
    return pd.concat(parts, ignore_index=True)


def paired(rows: pd.DataFrame, a: str, b: str) -> tuple[float, float, int]:
    """(mean, 95 % half-width, n) of reward(a) - reward(b) over the (map, start)s both ran."""
    w = rows.pivot_table(index=["map", "start_index"], columns="method", values="reward")
    return mean_ci((w[a] - w[b]).dropna())


def paired_table(sources: dict[str, pd.DataFrame], pairs=PAIRS) -> pd.DataFrame:
    """One row per (source, pair) whose methods both ran: mean, ci95, % of b's mean, n."""
    out = []
    for where, rows in sources.items():
        w = rows.pivot_table(index=["map", "start_index"], columns="method", values="reward")
        for a, b in pairs:
            if a not in w or b not in w:
                continue
            both = w[[a, b]].dropna()
            if both.empty:   # never on the same starts
                continue
            mean, ci, n = mean_ci(both[a] - both[b])
            mean_b = both[b].mean()
            out.append({"maps": where, "difference": f"{a} − {b}", "mean": mean, "ci95": ci,
                        "percent of b": 100 * mean / mean_b if mean_b else float("nan"), "n": n,
                        "mean a": both[a].mean(), "mean b": mean_b})
    return pd.DataFrame(out)


def paired_figure(sources: dict[str, pd.DataFrame], path: str | Path, baseline: str = "mapex") -> Path:
    """Reward minus ``baseline``'s, paired, for the methods of :data:`FIGURE_NAMES`, one panel
    per source; fixed rules hatched."""
    fig, axes = plt.subplots(1, len(sources), figsize=(6 * len(sources), 4.4), sharex=True,
                             squeeze=False)
    for ax, (where, rows), colour in zip(axes[0], sources.items(), ("C0", "C3", "C2")):
        mine = [m for m in FIGURE_NAMES if m in set(rows["method"])]
        n = 0
        for i, m in enumerate(mine):
            mean, ci, n = paired(rows, m, baseline)
            ax.barh(i, mean, xerr=ci, capsize=3, color=colour, alpha=0.8,
                    hatch="//" if m in RULES else None)
            ax.text(max(mean + ci, 0) + 5, i, f"{mean:+.0f}", va="center", ha="left", fontsize=7)
        ax.set_yticks(range(len(mine)), [FIGURE_NAMES[m] for m in mine], fontsize=8)
        ax.invert_yaxis()
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(f"{where} ({n} episodes per row)", fontsize=9)
        ax.set_xlabel(f"reward − {baseline}'s, paired over the same starts (95 % CI)", fontsize=8)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("Hatched: fixed rules (no learning) on MapExRL's slot set (by prediction score) or "
                 "No-Pred's (by utility score)", fontsize=9)
    fig.tight_layout()
    return save(fig, path)
