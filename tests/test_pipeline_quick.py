"""The quick profile of the whole pipeline, end to end (notebooks 00 -> 05 through papermill).

Runs in CI (about 3 minutes on 2 cores); deselect locally with ``-m "not pipeline"``.
"""
import subprocess
import sys

import pandas as pd
import pytest

from mapexrl import pipeline
from mapexrl.config import REPO_ROOT


@pytest.mark.pipeline
def test_quick_pipeline_from_scratch_then_skips():
    cmd = [sys.executable, "-m", "mapexrl.pipeline", "--profile", "quick"]
    res = subprocess.run(cmd + ["--from-scratch"], cwd=REPO_ROOT, capture_output=True, text=True,
                         timeout=None)  # no wall-clock limit: a busy machine must not fail it
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    paths = pipeline.stage_paths("quick")  # KTH maps: results/*_quick; else work/generated/quick
    for stage in pipeline.STAGES:
        for out in pipeline.stage_outputs(stage, paths):
            assert (REPO_ROOT / out).exists(), f"{stage.name} did not write {out}"
        assert f"[{stage.name}] done in" in res.stdout
    t2 = pd.read_csv(paths.results / "table2_quick" / "table2.csv")
    assert set(t2["method"]) == {"mapexrl", "mapex", "no_pred", "random", "nearest",
                                 "motion_primitive", "utility_greedy", "prediction_greedy",
                                 "random_utility_top_n", "lookahead_optimistic_1",
                                 "lookahead_predicted_1"}
    t1 = (paths.results / "user_study_quick" / "table1.md").read_text()
    assert "Human R1 *(quoted)*" in t1 and "MapExRL R3 |" in t1
    again = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True)
    assert again.returncode == 0
    assert again.stdout.count("up to date, skipped") == len(pipeline.STAGES)
