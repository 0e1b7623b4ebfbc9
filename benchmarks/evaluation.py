"""Wall time of the 75-episode Nearest + Random evaluation on 2 cores (into a temporary folder)."""
from __future__ import annotations

import tempfile
import time

from mapexrl import evaluation
from mapexrl.sources import maps_for

from .core import fig


def run(quick: bool = False) -> dict:
    ms = maps_for("test").maps
    starts = evaluation.load_eval_starts(ms, n=3 if quick else 15)
    eps = evaluation.episodes_for(["nearest", "random"], starts, seed=evaluation.STARTS_SEED)
    with tempfile.TemporaryDirectory() as tmp:
        spec = evaluation.RunSpec(out_dir=tmp, code_version=evaluation.code_version())
        t = time.perf_counter()
        evaluation.evaluate(eps, spec, n_jobs=-1, progress=False)
        wall = time.perf_counter() - t
    key = "evaluation_nearest_random_75ep_s" if not quick else "evaluation_nearest_random_quick_s"
    return {key: fig(wall, "s", "<= 180 s" if not quick else None),
            "evaluation_episodes": fig(len(eps), "episodes")}
