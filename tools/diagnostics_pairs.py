"""The paired differences quoted in results/diagnostics/README.md (sections 6 and 7).

    python tools/diagnostics_pairs.py   # -> results/diagnostics/paired.md
"""
import sys

import pandas as pd

from mapexrl.config import REPO_ROOT
from mapexrl.tables import df_to_markdown, mean_ci
sys.path.insert(0, str(REPO_ROOT))  # run as a script: make tools/ importable as a package
from tools.diagnostic_planners import SHORT_NAMES  # noqa: E402

R = REPO_ROOT / "results"
SOURCES = {"test maps (75 episodes)": ["evaluation/ensemble", "diagnostics/slot_rules"],
           "training maps (27 episodes)": ["diagnostics/train_maps", "diagnostics/train_maps_no_pred",
                                           "diagnostics/slot_rules_train"]}
PAIRS = [(m, "mapex") for m in ("prediction_greedy", "mapexrl", "random", "utility_greedy",
                                "no_pred", "random_utility")] + \
        [("no_pred", "mapexrl"), ("random_utility", "random"), ("mapexrl", "prediction_greedy"),
         ("no_pred", "utility_greedy")]
rows = []
for where, folders in SOURCES.items():
    df = pd.concat([pd.read_csv(R / f / "episodes.csv") for f in folders]).replace({"method": SHORT_NAMES})
    w = df.pivot_table(index=["map", "start_index"], columns="method", values="reward")
    for a, b in PAIRS:
        mean, ci, n = mean_ci((w[a] - w[b]).dropna())
        rows.append({"maps": where, "difference": f"{a} − {b}", "mean": mean, "ci95": ci,
                     "percent of b": 100 * mean / w[b].mean(), "n": n,
                     "mean a": w[a].mean(), "mean b": w[b].mean()})
table = pd.DataFrame(rows)
text = ("# Paired reward differences (same map and start), mean and 95 % t interval\n\n"
        "Command: `python tools/diagnostics_pairs.py`. Names: `prediction_greedy`, `utility_greedy`, "
        "`random_utility` are the rules of `tools/diagnostic_planners.py`.\n\n"
        + df_to_markdown(table, digits=1, index=False) + "\n")
(R / "diagnostics" / "paired.md").write_text(text)
print(text)
