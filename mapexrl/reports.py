"""The generated blocks of README.md and docs/*.md: result tables and figures copied from the
files that hold them, never typed.

``python -m mapexrl.reports`` rewrites every block ``<!-- name:start -->`` ... ``<!-- name:end -->``
of those files from its source (:data:`FILE_BLOCKS`, :data:`GENERATED_BLOCKS`); a block whose
source is missing is left as it is.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from .config import REPO_ROOT
from .pipeline import STAGES, stage_outputs, stage_paths
from .tables import df_to_markdown

#: blocks filled from result files: marker name -> file (relative to the repository)
FILE_BLOCKS = {"table2-observed": "results/evaluation/observed/table2.md",
               "predictor-quality": "results/predictor/quality.md",
               "table2": "results/table2/table2.md",
               "table1": "results/user_study/table1.md"}


def ranking_block() -> str | None:
    """Ranking of the methods by combined reward beside the paper's (results/table2/ranking.csv)."""
    path = REPO_ROOT / "results" / "table2" / "ranking.csv"
    if not path.exists():
        return None
    return df_to_markdown(pd.read_csv(path), digits=0, index=False)


def reward_block() -> str | None:
    """Table II's reward table alone (title and reward rows of results/table2/table2.md)."""
    path = REPO_ROOT / "results" / "table2" / "table2.md"
    if not path.exists():
        return None
    text = path.read_text()
    return text[:text.index("IoU (mean")].strip() if "IoU (mean" in text else text.strip()


def bench_block() -> str | None:
    """The figures of results/benchmarks.json, with their targets."""
    path = REPO_ROOT / "results" / "benchmarks.json"
    if not path.exists():
        return None
    rows = ["| figure | value | target |", "|---|---|---|"]
    for name, fig in sorted(json.loads(path.read_text()).items()):
        rows.append(f"| `{name}` | {fig['value']:.4g} {fig['unit']} | {fig.get('target') or ''} |")
    return "\n".join(rows)


def training_time_s(stage) -> float | None:
    """Wall time of the training recorded beside a training stage's weights, pauses excluded.

    Predictor: ``manifest.json`` (data generation + the three members); SAC / PPO: ``run.json``
    (``train_time_s`` summed over invocations, less ``paused_s``; older runs only have
    ``train_time_s_last_session``). None when the stage trains nothing or nothing is recorded.
    """
    if not stage.trains:
        return None
    first = REPO_ROOT / stage_outputs(stage, stage_paths("paper", kth=True))[0]  # the committed weights
    record = first if first.name == "manifest.json" else first.parent / "run.json"
    if not record.exists():
        return None
    d = json.loads(record.read_text())
    if "data_time_s" in d:
        return d["data_time_s"] + d.get("train_time_s", 0.0)
    t = d.get("train_time_s", d.get("train_time_s_last_session"))
    return None if t is None else t - d.get("paused_s", 0.0)


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 600 else (f"{s / 60:.0f} min" if s < 7200 else f"{s / 3600:.2f} h")


def _local_only(path) -> bool:
    """Files that stay local (.gitignore): training checkpoints, SB3's full model, quick-profile runs."""
    return ("checkpoint" in path.parts or path.name in ("checkpoint.pt", "model.zip")
            or any("_quick" in part for part in path.parts) or path.suffix == ".tmp")


def timings_block() -> str | None:
    """Wall time and disk of each pipeline stage (results/notebooks/timings.json), in stage order,
    with the from-scratch training time recorded beside each training stage's weights."""
    path = REPO_ROOT / "results" / "notebooks" / "timings.json"
    if not path.exists():
        return None
    runs = json.loads(path.read_text())
    rows = ["| stage | wall time (last run) | disk written | how it last ran | finished | training from scratch |",
            "|---|---|---|---|---|---|"]
    for stage in STAGES:
        t = runs.get(stage.name)
        train = training_time_s(stage)
        if t is None and train is None:
            continue
        train_txt = _duration(train) if train is not None else "—"
        if t is None:
            rows.append(f"| {stage.name} | — | — | not run yet by the pipeline | — | {train_txt} |")
            continue
        reused = "committed weights; episodes of the same run reused, the rest run"
        how = "from scratch" if t.get("from_scratch") else ("re-evaluated" if t.get("reevaluate")
                                                            else reused)
        rows.append(f"| {stage.name} | {_duration(t['seconds'])} | {t['disk_mb']:.1f} MB | {how} | "
                    f"{t['finished']} | {train_txt} |")
    sizes = []
    for root in ("weights", "results", "figures"):
        files = [f for f in (REPO_ROOT / root).rglob("*") if f.is_file() and not _local_only(f)] \
            if (REPO_ROOT / root).is_dir() else []
        sizes.append(f"`{root}/` {sum(f.stat().st_size for f in files) / 2 ** 20:.1f} MB")
    rows += ["", "Disk written is the growth of `weights/`, `results/`, `figures/` and `work/` during the "
             "stage; a re-evaluated stage deletes its episodes and writes them again, so it shows about "
             "0. What the committed outputs take on disk now: " + ", ".join(sizes) + "."]
    return "\n".join(rows)


#: blocks rendered by a function (None: leave the block as it is)
GENERATED_BLOCKS = {"table2-ranking": ranking_block, "table2-reward": reward_block,
                    "stage-timings": timings_block, "bench": bench_block}


def documents() -> list[Path]:
    """The files with generated blocks: README.md and docs/*.md."""
    return [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").glob("*.md"))]


def fill(text: str, bodies: dict[str, str]) -> str:
    """``text`` with each block named in ``bodies`` replaced by its body."""
    for name, body in bodies.items():
        start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
        text = re.sub(re.escape(start) + ".*?" + re.escape(end),
                      lambda _, b=body: f"{start}\n{b}\n{end}", text, flags=re.S)
    return text


def main() -> int:
    bodies = {name: (REPO_ROOT / rel).read_text().strip() for name, rel in FILE_BLOCKS.items()
              if (REPO_ROOT / rel).exists()}
    bodies.update({name: body for name, fn in GENERATED_BLOCKS.items() if (body := fn())})
    for doc in documents():
        text = doc.read_text()
        new = fill(text, bodies)
        if new != text:
            doc.write_text(new)
            print(f"updated {doc.relative_to(REPO_ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
