import json
import os
from pathlib import Path

import nbformat
import pytest

from mapexrl import artifacts, pipeline
from mapexrl.config import REPO_ROOT


@pytest.fixture
def tiny_stage(tmp_path, monkeypatch):
    """A one-cell notebook writing one output file under a temporary 'repository'."""
    nb = nbformat.v4.new_notebook()
    p = nbformat.v4.new_code_cell('profile = "paper"\ndata = None\nfrom_scratch = False')
    p.metadata["tags"] = ["parameters"]
    nb.cells = [p, nbformat.v4.new_code_cell(
        "import pathlib, time\n"
        f"out = pathlib.Path({str(tmp_path)!r}) / ('out_' + profile + '.txt')\n"
        "out.write_text(str(time.time_ns()))")]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    (tmp_path / "nb.ipynb").write_text(nbformat.writes(nb))
    monkeypatch.setattr(pipeline, "REPO_ROOT", tmp_path)
    monkeypatch.setattr(artifacts, "REPO_ROOT", tmp_path)  # where module_file finds the modules
    (tmp_path / "mapexrl").mkdir()
    (tmp_path / "notebooks").mkdir()
    return pipeline.Stage("tiny", "nb.ipynb", outputs=("out_{profile}.txt",))


def test_stage_runs_then_skips_then_reruns(tiny_stage, tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline, "stage_outputs",
                        lambda st, paths: [o.format(profile=paths.profile) for o in st.outputs])
    # the tiny notebook "imports" mapexrl.x of its temporary repository
    monkeypatch.setattr(pipeline, "imported_modules", lambda source: {"mapexrl", "mapexrl.x"})
    out = tmp_path / "out_paper.txt"
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs") == 0
    first = out.read_text()
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs") == 0
    assert out.read_text() == first  # unchanged inputs: skipped
    (tmp_path / "mapexrl" / "unread.py").write_text("changed = True\n")
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs") == 0
    assert out.read_text() == first  # a module the stage does not import: skipped
    (tmp_path / "mapexrl" / "x.py").write_text('"""Docstring."""\nchanged = True\n')
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs") == 0
    second = out.read_text()
    assert second != first  # a module the stage imports changed: rerun
    (tmp_path / "mapexrl" / "x.py").write_text('"""Another docstring."""\nchanged = True  # note\n')
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs") == 0
    assert out.read_text() == second  # only its documentation changed: skipped
    assert pipeline.run(stages=(tiny_stage,), from_scratch=True, out_dir=tmp_path / "runs") == 0
    assert out.read_text() != second  # --from-scratch: rerun
    assert (tmp_path / "runs" / "tiny.ipynb").exists()


def test_failing_stage_reports_and_stops(tiny_stage, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(pipeline, "stage_outputs", lambda st, paths: ["never_written.txt"])
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs") == 1
    assert "FAILED" in capsys.readouterr().err


def test_every_notebook_cell_compiles():
    """A syntax error in a notebook shows up here, not after minutes of a pipeline run."""
    for nb_path in sorted((REPO_ROOT / "notebooks").glob("*.ipynb")):
        nb = nbformat.read(nb_path, as_version=4)
        for i, cell in enumerate(nb.cells):
            if cell.cell_type == "code":
                compile(cell.source, f"{nb_path.name} cell {i}", "exec")


def test_notebooks_match_their_sources():
    """Every notebook is paired with jupytext (notebooks/jupytext.toml: ``ipynb,py:percent``) and
    has the cells of its ``.py`` twin: edit either in Jupyter (the pair is saved together) or the
    ``.py`` in an editor and run ``jupytext --sync notebooks/*.py``. No generator scripts."""
    import jupytext
    folder = REPO_ROOT / "notebooks"
    assert (folder / "jupytext.toml").read_text().strip() == 'formats = "ipynb,py:percent"'
    paired = sorted(p for p in folder.glob("*.py"))
    assert {p.stem for p in paired} == {p.stem for p in folder.glob("*.ipynb")} >= {
        "00_maps", "01_train_predictor", "02_train_mapexrl", "03_train_motion_primitive",
        "04_evaluate", "05_user_study", "06_diagnostics"}
    assert not list(folder.glob("src/make_*.py"))
    for py in paired:
        text = jupytext.read(py)
        have = nbformat.read(py.with_suffix(".ipynb"), as_version=4)
        assert [(c.cell_type, c.source) for c in text.cells] == \
            [(c.cell_type, c.source) for c in have.cells], f"{py.name}: run jupytext --sync {py}"


def test_no_train_skips_a_training_stage_without_weights(tiny_stage, tmp_path, monkeypatch, capsys):
    from dataclasses import replace
    monkeypatch.setattr(pipeline, "stage_outputs",
                        lambda st, paths: [o.format(profile=paths.profile) for o in st.outputs])
    trainer = replace(tiny_stage, trains=True)
    assert pipeline.run(stages=(trainer,), out_dir=tmp_path / "runs", no_train=True) == 0
    assert "skipped (--no-train)" in capsys.readouterr().out
    assert not (tmp_path / "out_paper.txt").exists()
    assert pipeline.run(stages=(trainer,), out_dir=tmp_path / "runs") == 0  # trains without it
    assert (tmp_path / "out_paper.txt").exists()


def test_only_and_reevaluate(tiny_stage, tmp_path, monkeypatch, capsys):
    from dataclasses import replace
    monkeypatch.setattr(pipeline, "stage_outputs",
                        lambda st, paths: [o.format(profile=paths.profile) for o in st.outputs])
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs", only=("nope",)) == 2
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs", only=("ti",)) == 0
    first = (tmp_path / "out_paper.txt").read_text()
    # --reevaluate reruns an evaluation stage although it is up to date, and only that one
    assert pipeline.run(stages=(tiny_stage,), out_dir=tmp_path / "runs", reevaluate=True) == 0
    assert (tmp_path / "out_paper.txt").read_text() == first
    ev = replace(tiny_stage, evaluates=True)
    nb = (tmp_path / "nb.ipynb").read_text().replace("from_scratch = False", "from_scratch = False\\nreevaluate = False")
    (tmp_path / "nb.ipynb").write_text(nb)
    assert pipeline.run(stages=(ev,), out_dir=tmp_path / "runs") == 0
    second = (tmp_path / "out_paper.txt").read_text()
    assert pipeline.run(stages=(ev,), out_dir=tmp_path / "runs", reevaluate=True) == 0
    assert (tmp_path / "out_paper.txt").read_text() != second
    timings = json.loads((tmp_path / "runs" / "timings.json").read_text())
    assert timings["tiny"]["reevaluate"] is True and timings["tiny"]["seconds"] > 0


def test_profile_setup_leaves_out_untrained_methods(capsys, kth_dir):
    quick = pipeline.profile_setup("quick", "mapex, no_such_weights_needed", kth_dir)
    assert quick.sfx == "_quick" and quick.predictor.startswith("ensemble:")
    assert quick.policy_dir.endswith("work/quick/policies")
    paper = pipeline.profile_setup("paper", "mapex", kth_dir)
    assert paper.predictor == "ensemble" and paper.policy_dir is None and paper.sfx == ""
    assert paper.methods == ("mapex",) and paper.untrained == {}
    from mapexrl.registry import missing_policy
    if missing_policy("no_pred"):
        s = pipeline.profile_setup("paper", "mapex,no_pred", kth_dir)
        assert s.methods == ("mapex",) and "no_pred" in s.untrained
        assert "no_pred is left out" in capsys.readouterr().out


@pytest.mark.parametrize("profile", ["paper", "quick"])
def test_a_run_on_other_maps_writes_only_under_work(tiny_stage, tmp_path, monkeypatch, capfd, profile):
    """No KTH maps: the stage's outputs, stamp, executed notebook and timings all go under
    work/generated/ (the notebook writes where stage_paths says); nothing under results/, figures/
    or weights/. The kernel talks IPC: ipykernel's TCP warning is not printed."""
    from dataclasses import replace
    empty = tmp_path / "no_maps"
    empty.mkdir()
    paths = pipeline.stage_paths(profile, empty)
    assert not paths.kth
    stage = replace(tiny_stage, outputs=("{results}/table{suffix}.md", "{figures}/fig{suffix}.png"))
    targets = [str(tmp_path / o) for o in pipeline.stage_outputs(stage, paths)]
    nb = nbformat.read(tmp_path / "nb.ipynb", as_version=4)
    nb.cells[1].source = ("import pathlib\n"
                          f"for p in {targets!r}:\n"
                          "    pathlib.Path(p).parent.mkdir(parents=True, exist_ok=True)\n"
                          "    pathlib.Path(p).write_text(profile)")
    nbformat.write(nb, tmp_path / "nb.ipynb")
    assert pipeline.run(profile, data_dir=str(empty), stages=(stage,)) == 0
    for top in ("results", "figures", "weights"):
        assert not (tmp_path / top).exists(), top
    root = tmp_path / "work" / "generated" / ("quick" if profile == "quick" else "")
    sfx = paths.suffix
    assert all(Path(t).exists() for t in targets) and all(t.startswith(str(root)) for t in targets)
    for f in (f"tiny{sfx}.stamp", f"tiny{sfx}.ipynb", f"timings{sfx}.json"):
        assert (root / "notebooks" / f).exists(), f
    out, err = capfd.readouterr()
    assert f"work/generated/{'quick/' if profile == 'quick' else ''}results/table2{sfx}/table2.md" in out
    assert "ran:      tiny" in out
    assert pipeline.TCP_WARNING not in out + err
    assert pipeline.run(profile, data_dir=str(empty), stages=(stage,)) == 0
    assert "tiny (up to date)" in capfd.readouterr().out


def test_a_stage_shows_its_progress_in_the_terminal(tmp_path, monkeypatch, capfd):
    """The kernel draws plain-text bars (MAPEXRL_PROGRESS=text) and its stderr reaches the terminal."""
    nb = nbformat.v4.new_notebook()
    p = nbformat.v4.new_code_cell('profile = "paper"\ndata = None\nfrom_scratch = False')
    p.metadata["tags"] = ["parameters"]
    nb.cells = [p, nbformat.v4.new_code_cell(
        "import os, pathlib, sys\n"
        "from mapexrl.progress import tqdm, TextTqdm\n"
        "assert tqdm is TextTqdm, tqdm\n"
        "for _ in tqdm(range(3), desc='tiny-stage-bar', mininterval=0): pass\n"
        f"pathlib.Path({str(tmp_path)!r}, 'out.txt').write_text(os.environ['MAPEXRL_PROGRESS'])")]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    (tmp_path / "nb.ipynb").write_text(nbformat.writes(nb))
    monkeypatch.setattr(pipeline, "REPO_ROOT", tmp_path)
    monkeypatch.setattr(artifacts, "REPO_ROOT", tmp_path)  # where module_file finds the modules
    monkeypatch.setattr(pipeline, "imported_modules", lambda source: {"mapexrl"})
    monkeypatch.setattr(pipeline, "stage_outputs", lambda st, paths: list(st.outputs))
    (tmp_path / "mapexrl").mkdir()
    (tmp_path / "notebooks").mkdir()
    monkeypatch.delenv("MAPEXRL_PROGRESS", raising=False)
    stage = pipeline.Stage("tiny", "nb.ipynb", outputs=("out.txt",))
    assert pipeline.run(stages=(stage,), out_dir=tmp_path / "runs") == 0
    err = capfd.readouterr().err
    assert "tiny-stage-bar" in err and "3/3" in err
    assert (tmp_path / "out.txt").read_text() == "text"
    assert "MAPEXRL_PROGRESS" not in os.environ  # restored after the run


def test_progress_bars_are_widgets_outside_the_pipeline(monkeypatch):
    import importlib
    import io

    from tqdm.auto import tqdm as auto

    from mapexrl import progress
    monkeypatch.setenv("MAPEXRL_PROGRESS", "text")
    assert importlib.reload(progress).tqdm is progress.TextTqdm
    bar = progress.TextTqdm(total=1, file=io.StringIO())
    assert bar.mininterval == progress.TEXT_INTERVAL_S and bar.ascii
    bar.close()
    monkeypatch.delenv("MAPEXRL_PROGRESS")
    assert importlib.reload(progress).tqdm is auto
