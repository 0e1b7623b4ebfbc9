"""Paired reward differences of the successors on the generated evaluation plans (issue 15,
item 7): the pairs of ``results/diagnostics/paired.md`` whose methods both ran, over the same
(plan, start), with how many episodes of the two are identical::

    python -m benchmarks.generated_paired results/evaluation_generated_plans

Writes ``paired.md`` into that folder and prints it."""
from __future__ import annotations

import argparse
from pathlib import Path

from mapexrl.diagnostics.pairs import load_episodes, paired_table
from mapexrl.tables import df_to_markdown


def identical(w, a: str, b: str) -> int:
    """Episodes (same plan and start; ``w``: rewards, plan and start x method) whose rewards
    are equal to the last bit."""
    both = w[[a, b]].dropna()
    return int((both[a] == both[b]).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.generated_paired", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", type=Path, help="an evaluation folder (episodes.csv)")
    a = ap.parse_args(argv)
    if not (a.folder / "episodes.csv").exists():
        raise SystemExit(f"{a.folder}: no episodes.csv (run python -m mapexrl evaluate --out there)")
    rows = load_episodes([a.folder])
    table = paired_table({a.folder.name: rows})
    if table.empty:
        raise SystemExit(f"{a.folder}: no pair of methods of results/diagnostics/paired.md ran there")
    w = rows.pivot_table(index=["map", "start_index"], columns="method", values="reward")
    table["identical"] = [identical(w, *d.split(" − ")) for d in table["difference"]]
    means = rows.groupby("method")["reward"].mean().sort_values(ascending=False)
    text = (f"# Paired differences on {a.folder.name}\n\nWritten by `python -m "
            f"benchmarks.generated_paired {a.folder}`: reward(a) − reward(b) over the (plan, "
            f"start)s both ran, mean and 95 % t half-width; *identical*: episodes whose rewards "
            f"are equal.\n\n" + df_to_markdown(table.drop(columns=["maps"]), digits=1, index=False)
            + "\n\nMean reward per method: "
            + ", ".join(f"{m} {v:.1f}" for m, v in means.items()) + "\n")
    (a.folder / "paired.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
