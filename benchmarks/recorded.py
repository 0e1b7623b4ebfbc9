"""Figures recorded by the runs themselves (no computation here): the wall time of the policy
training runs (``run.json`` beside the weights), the wall time of the last fresh-clone
``./reproduce.sh --reevaluate`` (``results/notebooks/fresh_clone_run.json``) and the headline
numbers of Table II (``results/table2/``). ``python -m benchmarks --only recorded`` copies them into
results/benchmarks.json."""
from __future__ import annotations

import json
import re

import pandas as pd

from mapexrl.config import REPO_ROOT

from .core import fig


def run(quick: bool = False) -> dict:
    out = {}
    # SB3 runs (mapexrl.rl.training) count environment steps and may record pauses; the
    # successors' runs (mapexrl.rl.plus) count decisions and never pause
    for variant in ("mapexrl", "no_pred", "motion_primitive", "mapexrl_plus", "no_pred_plus",
                    "mapexrl_plus_lookahead", "no_pred_plus_lookahead"):
        path = REPO_ROOT / "weights" / "policies" / variant / "run.json"
        if not path.exists() or not (path.parent / "policy.pt").exists():
            continue
        info = json.loads(path.read_text())
        wall = info.get("train_time_s", info.get("train_time_s_last_session"))  # all invocations
        if wall is not None:
            paused = info.get("paused_s", 0.0)
            out[f"train_{variant}_wall_h"] = fig(wall / 3600, f"h wall (recorded at training; "
                                                 f"{paused / 60:.0f} min of it paused)")
            # the bar counts the run's own time: not the pauses it spent stopped for other jobs
            threads = info.get("config", {}).get("threads")
            out[f"train_{variant}_unpaused_h"] = fig((wall - paused) / 3600, "h wall, pauses excluded"
                                                     + (f", {threads} torch thread(s)" if threads else ""),
                                                     "<= 3 h" if variant != "motion_primitive" else None)
            steps = info.get("num_timesteps", info.get("decisions"))
            out[f"train_{variant}_steps_per_s"] = fig(steps / max(wall - paused, 1e-9),
                                                      "environment steps/s (unpaused)")
    fresh = REPO_ROOT / "results" / "notebooks" / "fresh_clone_run.json"
    if fresh.exists():  # written beside the executed notebooks by the fresh-clone run it describes
        rec = json.loads(fresh.read_text())
        out["reproduce_fresh_clone_min"] = fig(rec["wall_s"] / 60, f"min wall, fresh clone, "
                                               f"./reproduce.sh --reevaluate at {rec['commit']}",
                                               "<= 45 min")
    for name, key, what, target in (
            ("fresh_clone_skip.json", "reproduce_fresh_clone_skip_min",
             "./reproduce.sh, every stage up to date", "<= 5 min, git status clean"),
            ("quick_from_scratch.json", "reproduce_quick_from_scratch_min",
             "./reproduce.sh --profile quick --from-scratch", "<= 5 min on 2 idle cores")):
        path = REPO_ROOT / "results" / "notebooks" / name
        if path.exists():   # written by hand from the timed run it describes (its command inside)
            rec = json.loads(path.read_text())
            out[key] = fig(rec["wall_s"] / 60, f"min wall, fresh clone, {what} at {rec['commit']}",
                           target)
    summary = REPO_ROOT / "results" / "table2" / "table2.csv"
    if summary.exists():
        s = pd.read_csv(summary)
        rew = s[(s.metric == "reward") & (s["map"] == "Combined")].set_index("method")
        for method, r in rew.iterrows():
            paper = (f"paper {r['paper_mean']:.0f}" if pd.notna(r["paper_mean"])
                     else "no paper figure")
            out[f"table2_{method}_combined_reward"] = fig(r["mean"], f"reward (± {r['ci95']:.0f}, "
                                                          f"{paper})")
        imp = REPO_ROOT / "results" / "table2" / "improvements.csv"
        if imp.exists():
            for r in pd.read_csv(imp).itertuples():
                # the combined figures are the paper's quoted ones (its text's rounding)
                if pd.notna(r.ours_percent) and (r.quoted or not r.comparison.endswith(", Combined")):
                    key = "table2_improvement_" + re.sub(
                        r"[^a-z0-9]+", "_", r.comparison.lower().replace("+", "_plus")).strip("_")
                    paper = f"paper {r.paper_percent:+.1f} %" if pd.notna(r.paper_percent) \
                        else "no paper figure"
                    out[key] = fig(r.ours_percent, f"% ({paper})")
    return out
