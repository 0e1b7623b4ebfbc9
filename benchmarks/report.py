"""Render results/benchmarks.json and the result tables into README.md (between their markers).

``python -m benchmarks.report`` — the README's numbers are copied from the JSON, never typed.
"""
from __future__ import annotations

import json
import re

from mapexrl.config import REPO_ROOT

START, END = "<!-- bench:start -->", "<!-- bench:end -->"

#: README blocks filled from result files: marker name -> file (relative to the repository)
FILE_BLOCKS = {"table2-observed": "results/evaluation/observed/table2.md",
               "predictor-quality": "results/predictor/quality.md",
               "table2": "results/table2/table2.md",
               "table1": "results/user_study/table1.md"}


def ranking_block() -> str | None:
    """Ranking of the methods by combined reward beside the paper's (results/table2/ranking.csv)."""
    path = REPO_ROOT / "results" / "table2" / "ranking.csv"
    if not path.exists():
        return None
    import pandas as pd
    from mapexrl.tables import df_to_markdown
    return df_to_markdown(pd.read_csv(path), digits=0, index=False)


def timings_block() -> str | None:
    """Wall time and disk of each pipeline stage (results/notebooks/timings.json)."""
    path = REPO_ROOT / "results" / "notebooks" / "timings.json"
    if not path.exists():
        return None
    rows = ["| stage | wall time | disk written | how it last ran | finished |", "|---|---|---|---|---|"]
    for name, t in json.loads(path.read_text()).items():
        how = "from scratch" if t.get("from_scratch") else ("re-evaluated" if t.get("reevaluate")
                                                            else "committed weights / episodes reused")
        rows.append(f"| {name} | {t['seconds']:.0f} s | {t['disk_mb']:.1f} MB | {how} | {t['finished']} |")
    return "\n".join(rows)


#: README blocks rendered by a function (None: leave the block as it is)
GENERATED_BLOCKS = {"table2-ranking": ranking_block, "stage-timings": timings_block}


def table(results: dict) -> str:
    rows = ["| figure | value | target |", "|---|---|---|"]
    for name, fig in sorted(results.items()):
        rows.append(f"| `{name}` | {fig['value']:.4g} {fig['unit']} | {fig.get('target') or ''} |")
    return "\n".join(rows)


def main() -> int:
    results = json.loads((REPO_ROOT / "results" / "benchmarks.json").read_text())
    readme = REPO_ROOT / "README.md"
    text = readme.read_text()
    block = f"{START}\n{table(results)}\n{END}"
    if START in text:
        text = re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block, text, flags=re.S)
    else:
        text = text.replace("BENCH_TABLE", block)
    bodies = {name: (REPO_ROOT / rel).read_text().strip() for name, rel in FILE_BLOCKS.items()
              if (REPO_ROOT / rel).exists()}
    bodies.update({name: body for name, fn in GENERATED_BLOCKS.items() if (body := fn())})
    for name, body in bodies.items():
        start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
        if start in text:
            text = re.sub(re.escape(start) + ".*?" + re.escape(end),
                          lambda _, b=body: f"{start}\n{b}\n{end}", text, flags=re.S)
    readme.write_text(text)
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
