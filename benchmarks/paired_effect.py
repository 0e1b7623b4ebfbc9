"""The effect of one change (retrained policies, another inference precision, ...), paired
(same method, map and start), from two evaluation folders, before and after (for example a copy
kept under ``results/effects/`` and the committed Table II episodes)::

    python -m benchmarks.paired_effect results/effects/plus_retrain_before \
        results/evaluation/ensemble --out results/plus/retrain.md

Only the episodes both folders hold are compared (``mapexrl.effects.paired``: means before /
after, the paired difference with its 95 % t interval, n). Written as Markdown with the two
folders' recorded commands, so that the table names what produced it."""
from __future__ import annotations

import argparse
from pathlib import Path

from mapexrl.config import REPO_ROOT
from mapexrl.effects import paired
from mapexrl.tables import df_to_markdown


def _rel(p: Path) -> str:
    p = p.resolve()
    return str(p.relative_to(REPO_ROOT)) if p.is_relative_to(REPO_ROOT) else str(p)


def _command(folder: Path, results: Path = REPO_ROOT / "results") -> str:
    """What made the folder's episodes: its own ``command.txt``; the records of the pipeline's
    stages that write their episodes there (stage 04 logs its runs beside Table II, in
    ``results/table2/command.txt``, naming "episodes in <folder>"); and ``source.txt``, which a
    copy kept under ``results/effects/`` carries."""
    path = folder / "command.txt"
    parts = [path.read_text().strip() if path.exists() else "(no command.txt)"]
    mark = f"episodes in {_rel(folder)} "
    for other in sorted(results.glob("*/command.txt")):
        if other.resolve() != path.resolve() and mark in other.read_text():
            parts.append(f"# {_rel(other)}\n{other.read_text().strip()}")
    if (folder / "source.txt").exists():
        parts.append(f"# {_rel(folder / 'source.txt')}\n{(folder / 'source.txt').read_text().strip()}")
    return "\n".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.paired_effect", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("before", type=Path, help="evaluation folder of the policies before")
    ap.add_argument("after", type=Path, help="evaluation folder of the policies after")
    ap.add_argument("--out", type=Path, help="Markdown file to write (else printed only)")
    ap.add_argument("--title", default="Paired effect on the test episodes")
    ap.add_argument("--data", help="folder of maps in MapEx format")
    a = ap.parse_args(argv)
    for f in (a.before, a.after):
        if not (f / "episodes").is_dir():
            raise SystemExit(f"{f}: no episodes/ folder (not an evaluation output)")
    table = paired([a.before], [a.after], data_dir=a.data)
    if table.empty:
        raise SystemExit(f"{a.before} and {a.after} have no episode in common")
    table = table.drop(columns=["left building before", "left building after", "before from"])

    text = (f"# {a.title}\n\nWritten by `python -m benchmarks.paired_effect {_rel(a.before)} "
            f"{_rel(a.after)}`. Paired difference = after - before (reward), mean and 95 % t "
            f"interval over the episodes both folders hold.\n\n"
            + df_to_markdown(table, digits=1, index=False)
            + f"\n\nBefore ({_rel(a.before)}):\n\n```\n{_command(a.before)}\n```\n\n"
            f"After ({_rel(a.after)}):\n\n```\n{_command(a.after)}\n```\n")
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
