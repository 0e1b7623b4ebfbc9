"""The effect of one code change on record by itself: paired differences between two evaluation
folders (same method, map and start), per map and combined, and how many episodes left the
building (a pose in ``Map.exterior``).

    python -m mapexrl.effects   # -> results/effects/README.md (the pairs of EFFECTS below)
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from .config import REPO_ROOT
from .evaluation import load_episode, load_rows, row_key
from .maps import load_map
from .tables import COMBINED, df_to_markdown, map_label, mean_ci

RESULTS = REPO_ROOT / "results"
EFFECTS_DIR = RESULTS / "effects"

#: the evaluation folder of Table II (an after side that later changes keep moving)
TODAY = "evaluation/ensemble"
#: (title, before folders, after folders, what changed); folders under results/, an episode
#: found in several is taken from the first
EFFECTS = [
    ("The robot stays in the building (issue 14 item 0)", ["effects/exterior_before"],
     ["effects/exterior_after"],
     "base code 0a0eef2 -> 0665d2e: the free space outside the building is not drivable and holds "
     "no frontier"),
    ("Per-cell stop rule of the prediction score (issue 14 item 1)",
     ["effects/exterior_after", "evaluation/ensemble", "diagnostics/slot_rules"],
     ["effects/stop_rule"],
     "0665d2e -> f40fb14: a beam stops at the first cell with mean >= 0.8 instead of where the "
     "summed mean reaches 0.8. Maps 4 and 5 have no exterior, so there 0665d2e runs the base "
     "code, whose episodes equal the committed ones (effects/exterior_before/source.txt): those "
     "are the baseline. Map 3 was not rerun with the stop rule (time)"),
    ("Prediction score sums the total predictive variance (issue 14)",
     ["effects/total_variance_before"], [TODAY],
     "8edf038 -> 89ecdcc: the prediction score sums p(1 - p) of the ensemble mean instead of the "
     "variance across the members; the methods that read it (the prediction rule, the Random Policy, MapExRL, "
     "MapExRL+, whose policies were trained with the old sum), all 75 starts"),
    ("Predicted map binarised at the calibrated wall threshold (issue 14)",
     ["effects/wall_threshold_before"], [TODAY],
     "7ad55de -> 0f8ee43: a cell of the predicted map is a wall where the "
     "ensemble mean is >= 0.35 (chosen on validation maps, mapexrl.prediction.calibrate) instead "
     "of 0.5; it moves every method's IoU and reward. MapExRL+ and No-Pred+ were also retrained "
     "(with this threshold and the total-variance score), so their rows carry both changes"),
    ("Predicted walls thinned to the ridges of the mean (issue 14)",
     ["effects/ridge_before"], [TODAY],
     "cd71a5e -> 2c0e25a: a cell of the predicted map is a wall where the ensemble mean is >= "
     "0.15 and a ridge of the mean on the predictor grid (mapexrl.walls, chosen on validation "
     "maps, calibrate --rule ridge) instead of mean >= 0.35; it moves every method's IoU, reward "
     "and IoU stop; the imagined building of the lookahead rows keeps the plain cut at 0.35, and "
     "no policy was retrained then (the four successors were retrained since, in sessions 24 "
     "and 25: the two sections below)"),
    ("MapExRL+ and No-Pred+ retrained with the ridge rule (issue 15, session 24)",
     ["effects/plus_retrain_before"], [TODAY],
     "45c6961 -> 48553e0: the two successors trained again with the current code (ridge wall "
     "rule) by their committed command; results/plus/retrain.md"),
    ("The lookahead successors retrained with the ridge rule (issue 15, session 25)",
     ["effects/lookahead_retrain_before"], [TODAY],
     "733226d -> 5ac41c4: MapExRL+ (lookahead) and No-Pred+ (lookahead) trained again with the "
     "current code by their committed command; results/plus_lookahead/retrain.md"),
    ("MapExRL and No-Pred retrained with the paper profile (issue 15, sessions 25-27)",
     ["effects/paper_retrain_before"], [TODAY],
     "b0dc9be -> ddccd56 (MapExRL) and 09cda4b (No-Pred): the two paper-faithful policies trained "
     "again with the paper's hyper-parameters on the current predictor and code (one thread "
     "each); results/effects/paper_retrain.md"),
]


def short_method(name: str) -> str:
    """``tools.diagnostic_planners:UtilityGreedy`` -> ``utility_greedy``; other names unchanged."""
    if ":" not in name:
        return name
    cls = name.rpartition(":")[2]
    return "".join("_" + ch.lower() if ch.isupper() and i else ch.lower()
                   for i, ch in enumerate(cls))


def left_building(folder: Path, rows: pd.DataFrame, data_dir=None) -> pd.Series:
    """bool per row: some pose of the episode's trajectory lies in its map's exterior."""
    ext = {m: load_map(m, data_dir).exterior for m in rows["map"].unique()}
    out = []
    for row in rows.itertuples():
        t = load_episode(folder, row_key(row))["trajectory"].astype(np.int64)
        out.append(bool(ext[row.map][t[:, 0], t[:, 1]].any()))
    return pd.Series(out, index=rows.index)


def _rows(folders: Sequence[Path], data_dir=None) -> pd.DataFrame:
    """The finished rows of ``folders`` (an episode in several: the first folder's), with the
    folder each came from and whether it left the building."""
    parts = []
    for folder in folders:
        df = load_rows(folder)
        if not len(df):
            continue
        df["left_building"] = left_building(folder, df, data_dir)
        folder = folder.resolve()
        df["folder"] = str(folder.relative_to(RESULTS) if folder.is_relative_to(RESULTS)
                           else folder.name)
        parts.append(df)
    df = pd.concat(parts, ignore_index=True)
    return df.drop_duplicates(["method", "map", "start_index"]).set_index(
        ["method", "map", "start_index"])


def paired(before: Path | Sequence[Path], after: Path | Sequence[Path], metric: str = "reward",
           data_dir=None) -> pd.DataFrame:
    """One row per (method, map and Combined) over the episodes finished in both: means before
    / after, the paired difference with its 95 % t interval, n, the episodes with a pose
    outside the building before / after, the pairs whose episode seeds differ (harmless for
    deterministic planners), and the folders the "before" episodes came from."""
    frames = {name: _rows([folders] if isinstance(folders, Path) else folders, data_dir)
              for name, folders in (("before", before), ("after", after))}
    common = frames["before"].index.intersection(frames["after"].index)
    b, a = frames["before"].loc[common], frames["after"].loc[common]
    rows = []
    for method in dict.fromkeys(common.get_level_values("method")):
        maps_ = sorted(set(b.loc[method].index.get_level_values("map")), key=map_label)
        for label, sel in [(map_label(m), [m]) for m in maps_] + [(COMBINED, maps_)]:
            bb = b.loc[method].loc[sel]
            aa = a.loc[method].loc[sel]
            mean, ci, n = mean_ci(aa[metric] - bb[metric])
            rows.append({"method": short_method(method), "map": label,
                         f"{metric} before": bb[metric].mean(), f"{metric} after": aa[metric].mean(),
                         "paired difference": mean, "ci95": ci, "n": n,
                         "left building before": int(bb["left_building"].sum()),
                         "left building after": int(aa["left_building"].sum()),
                         "seeds differ": int((bb["seed"] != aa["seed"]).sum()),
                         "before from": ", ".join(sorted(set(bb["folder"])))})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.effects", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="folder of maps in MapEx format")
    args = ap.parse_args(argv)
    parts = ["# Effects of single changes, paired (same method, map and start)\n",
             "Written by `python -m mapexrl.effects`. Each folder below holds the episodes of "
             "`python -m mapexrl evaluate` (its `command.txt` and `config.json` beside them), run "
             "on the code named, with the committed ensemble (`--predictor ensemble`) on the test "
             "maps' fixed starts; `source.txt` in each folder lists its invocations and which "
             "were stopped early. Rows pair the episodes finished on both sides (n). Paired "
             "difference = after - before, mean and 95 % t interval over the episodes. *Left "
             "building*: episodes with a pose in the free space outside the building "
             "(`Map.exterior`). *Before from*: the folder of the baseline episodes. An after side "
             f"of `{TODAY}` is today's Table II, not a copy made just after the change: its "
             "difference holds every change made since as well (the sections that follow).\n"]
    for title, before, after, what in EFFECTS:
        missing = [f for f in before + after if not (RESULTS / f / "episodes").is_dir()]
        if missing:
            print(f"({', '.join(missing)} not evaluated yet: {title} left out)")
            continue
        table = paired([RESULTS / f for f in before], [RESULTS / f for f in after],
                       data_dir=args.data)
        today = " (today's Table II)" if after == [TODAY] else ""
        parts.append(f"## {title}\n\n{' + '.join(before)} -> {' + '.join(after)}{today}: {what}.\n\n"
                     + df_to_markdown(table, digits=1, index=False) + "\n")
    text = "\n".join(parts)
    (EFFECTS_DIR / "README.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
