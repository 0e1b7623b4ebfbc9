"""Render results/benchmarks.json as a Markdown table into README.md (between the bench markers).

``python -m benchmarks.report`` — the README's numbers are copied from the JSON, never typed.
"""
from __future__ import annotations

import json
import re

from mapexrl.config import REPO_ROOT

START, END = "<!-- bench:start -->", "<!-- bench:end -->"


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
    readme.write_text(text)
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
