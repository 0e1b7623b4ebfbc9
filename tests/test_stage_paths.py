"""Where a pipeline run writes (:func:`mapexrl.pipeline.stage_paths`): on the KTH maps the
committed folders, exactly as before; on any other maps only git-ignored folders under work/.
And what a run tells its user: the closing summary, no kernel TCP warning, progress bars."""
import os
import shutil
import subprocess

import numpy as np
import pytest

from mapexrl import pipeline
from mapexrl.config import REPO_ROOT

#: stage inputs that are not outputs of a run (read, never written by the pipeline)
FIXED_INPUTS = {"mapexrl/data", "results/user_study/sessions"}


def _git(*args, stdin: str | None = None) -> str | None:
    if shutil.which("git") is None or not (REPO_ROOT / ".git").exists():
        return None
    res = subprocess.run(["git", *args], cwd=REPO_ROOT, input=stdin, capture_output=True, text=True)
    return res.stdout


def test_kth_is_told_by_the_data_folder(kth_dir, tmp_path):
    assert pipeline.is_kth_data(kth_dir) and pipeline.stage_paths("paper", kth_dir).kth
    (tmp_path / "empty").mkdir()
    for data in (tmp_path / "empty", tmp_path / "missing"):
        assert not pipeline.is_kth_data(data) and not pipeline.stage_paths("quick", data).kth
    assert pipeline.stage_paths("paper", tmp_path / "missing", kth=True).kth


@pytest.mark.parametrize("profile", ["paper", "quick"])
def test_other_maps_write_only_under_work_generated(profile, tmp_path):
    paths = pipeline.stage_paths(profile, tmp_path / "no_maps")
    root = "work/generated/quick/" if profile == "quick" else "work/generated/"
    written = []
    for stage in pipeline.STAGES:
        written += pipeline.stage_outputs(stage, paths)
        # inputs made by earlier stages (weights, Table II) are the run's own, not the committed ones
        written += [p for p in pipeline.stage_inputs(stage, paths) if p not in FIXED_INPUTS]
        written += [paths.rel(paths.stamp(stage.name)), paths.rel(paths.executed(stage.name))]
    written += [paths.rel(p) for p in (paths.timings, paths.episodes, paths.figures, paths.results,
                                       paths.weights, paths.policies)]
    assert all(p.startswith(root) for p in written), [p for p in written if not p.startswith(root)]
    assert paths.predictor == f"ensemble:{REPO_ROOT}/{root}weights/predictor"
    assert paths.policy_dir == str(REPO_ROOT / root / "weights" / "policies")
    setup = pipeline.profile_setup(profile, "mapex", tmp_path / "no_maps")
    assert setup.paths == paths and setup.pred_label == f"ensemble:{root}weights/predictor"
    assert setup.sfx == paths.suffix == ("_quick" if profile == "quick" else "")
    ignored = _git("check-ignore", "--stdin", stdin="\n".join(written) + "\n")
    if ignored is not None:  # all git-ignored: `git status --porcelain` stays clean
        assert set(ignored.split()) == set(written)


def test_kth_paths_are_the_committed_ones(kth_dir):
    paper, quick = pipeline.stage_paths("paper", kth_dir), pipeline.stage_paths("quick", kth_dir)
    assert (paper.figures, paper.results, paper.weights, paper.notebooks, paper.suffix) == \
        (REPO_ROOT / "figures", REPO_ROOT / "results", REPO_ROOT / "weights",
         REPO_ROOT / "results" / "notebooks", "")
    assert paper.episodes == REPO_ROOT / "results" / "evaluation" / "ensemble"
    assert (paper.predictor, paper.policy_dir) == ("ensemble", None)
    assert (quick.figures, quick.results, quick.weights, quick.notebooks, quick.suffix) == \
        (REPO_ROOT / "figures", REPO_ROOT / "results", REPO_ROOT / "work" / "quick",
         REPO_ROOT / "results" / "notebooks", "_quick")
    assert quick.episodes == REPO_ROOT / "work" / "quick" / "evaluation"
    # the committed stamps are those the pipeline reads
    # (quick-profile stamps of a local run sit beside them, ignored by git)
    committed = sorted(p for p in (REPO_ROOT / "results" / "notebooks").glob("*.stamp")
                       if not p.name.endswith("_quick.stamp"))
    assert committed
    stamps = {paper.stamp(st.name) for st in pipeline.STAGES}
    assert set(committed) <= stamps
    assert paper.timings == REPO_ROOT / "results" / "notebooks" / "timings.json"
    assert quick.stamp("04_evaluate").name == "04_evaluate_quick.stamp"
    outs = {st.name: pipeline.stage_outputs(st, quick) for st in pipeline.STAGES}
    assert outs["01_train_predictor"][0] == "work/quick/predictor/manifest.json"
    assert "results/table2_quick/table2.md" in outs["04_evaluate"]
    assert "figures/test_maps_quick.png" in outs["00_maps"]
    assert pipeline.stage_inputs(pipeline.STAGES[-1], quick)[1] == "results/table2_quick/table2.csv"
    # every output of the paper profile on the KTH maps is a committed file
    paper_outs = [o for st in pipeline.STAGES for o in pipeline.stage_outputs(st, paper)]
    assert "weights/predictor/manifest.json" in paper_outs
    tracked = _git("ls-files", "--", *paper_outs)
    if tracked is not None:
        assert set(tracked.split()) == set(paper_outs)


def test_a_profile_name_still_gives_the_outputs(kth_dir):
    stage = pipeline.STAGES[0]
    assert pipeline.stage_outputs(stage, "quick", kth_dir) == \
        pipeline.stage_outputs(stage, pipeline.stage_paths("quick", kth_dir))


@pytest.mark.parametrize("profile,kth,table2,table1,figures,notebooks", [
    ("paper", True, "results/table2/table2.md", "results/user_study/table1.md", "figures/",
     "results/notebooks/"),
    ("quick", True, "results/table2_quick/table2.md", "results/user_study_quick/table1.md",
     "figures/  (*_quick.png)", "results/notebooks/  (*_quick.ipynb)"),
    ("paper", False, "work/generated/results/table2/table2.md",
     "work/generated/results/user_study/table1.md", "work/generated/figures/",
     "work/generated/notebooks/"),
    ("quick", False, "work/generated/quick/results/table2_quick/table2.md",
     "work/generated/quick/results/user_study_quick/table1.md",
     "work/generated/quick/figures/  (*_quick.png)",
     "work/generated/quick/notebooks/  (*_quick.ipynb)"),
])
def test_summary_names_the_run_s_outputs(profile, kth, table2, table1, figures, notebooks):
    paths = pipeline.stage_paths(profile, kth=kth)
    timings = [{"stage": "00_maps", "status": "ran", "seconds": 4.2},
               {"stage": "01_train_predictor", "status": "skipped", "why": "up to date"},
               {"stage": "02_train_mapexrl", "status": "skipped", "why": "--no-train"}]
    text = pipeline.run_summary(paths, timings, 12.0)
    assert f"Table II            {table2}" in text and f"Table I             {table1}" in text
    assert f"figures             {figures}" in text and f"executed notebooks  {notebooks}" in text
    assert "ran:      00_maps (4.2 s)" in text
    assert "skipped:  01_train_predictor (up to date), 02_train_mapexrl (--no-train)" in text
    assert ("KTH maps" in text) == kth and ("GENERATED" in text) == (not kth)
    assert "total 12.0 s" in text
    if not (REPO_ROOT / table2).exists():
        assert f"{table2}  (not written yet)" in text


def test_kernels_talk_ipc_so_ipykernel_does_not_warn(tmp_path):
    cfg = pipeline.kernel_config(tmp_path)
    if os.name == "posix":
        assert cfg.KernelManager.transport == "ipc"
        assert cfg.KernelManager.ip.startswith(str(tmp_path))
    # the message it avoids is ipykernel's own (the kernel process logs it; no Python warning);
    # read, not imported: importing ipykernel here would change what tqdm.auto picks later
    import importlib.util
    from pathlib import Path
    kernelapp = Path(importlib.util.find_spec("ipykernel").origin).parent / "kernelapp.py"
    assert pipeline.TCP_WARNING in kernelapp.read_text()


def test_quality_scoring_shows_progress(small_map, capsys):
    from mapexrl.grid import UNKNOWN
    from mapexrl.prediction.quality import evaluate_quality
    from mapexrl.predictors import FixedPredictor
    gt = small_map.ground_truth.astype(np.float32)
    snap = {"map": small_map.map_id, "start_index": 0, "planner": "none", "level": 0.2,
            "coverage": 0.0, "observed": np.full(small_map.shape, UNKNOWN, np.float32)}
    evaluate_quality([small_map], [snap], {"gt": FixedPredictor(gt, np.zeros_like(gt))})
    assert "test snapshots: scoring" in "".join(capsys.readouterr())
    evaluate_quality([small_map], [snap], {"gt": FixedPredictor(gt, np.zeros_like(gt))}, progress=False)
    assert "test snapshots" not in "".join(capsys.readouterr())
