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
               "table2-ensemble": "results/evaluation/ensemble/table2.md",
               "predictor-quality": "results/predictor/quality.md"}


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
    for name, rel in FILE_BLOCKS.items():
        start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
        path = REPO_ROOT / rel
        if start in text and path.exists():
            body = path.read_text().strip()
            text = re.sub(re.escape(start) + ".*?" + re.escape(end),
                          lambda _: f"{start}\n{body}\n{end}", text, flags=re.S)
    readme.write_text(text)
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
