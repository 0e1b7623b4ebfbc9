"""One configuration from the command line to the simulator: the run options (budget, N,
starts, seed, data folder) under one name each."""
import json

import pandas as pd
import pytest

from mapexrl import cli
from mapexrl.config import OPTIONS, Config, configure, option_default
from mapexrl.generator import generate_floor_plan, write_mapex


def test_configure_sets_the_named_fields():
    cfg = configure(budget=60, top_n=4, starts=2, seed=9, data="my/maps")
    assert cfg.episode.budget_steps == 60 and cfg.scoring.top_n == 4
    assert cfg.evaluation.starts == 2 and cfg.evaluation.seed == 9 and cfg.data_dir == "my/maps"
    assert configure(budget=None) == Config()
    assert option_default("budget") == 500 and option_default("top_n") == 10
    with pytest.raises(ValueError, match="unknown option"):
        configure(budgets=1)
    with pytest.raises(ValueError, match="budget must be a positive integer"):
        configure(budget=0)


def test_notebook_parameters_are_the_cli_options():
    """The evaluation notebook takes every run option under the CLI's name."""
    import nbformat
    from mapexrl.config import REPO_ROOT
    nb = nbformat.read(REPO_ROOT / "notebooks" / "04_evaluate.ipynb", as_version=4)
    params = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    names = {line.split("=")[0].strip() for line in params.source.splitlines()
             if "=" in line and not line.startswith("#")}
    assert set(OPTIONS) | {"data", "methods", "jobs", "out"} <= names


def test_cli_budget_reaches_the_episodes(tmp_path, capsys):
    plan = generate_floor_plan(21, height_m=13.0, width_m=40.0, map_id="alpha", exterior_doors=0)
    write_mapex(plan, tmp_path / "maps")
    out = tmp_path / "out"
    rc = cli.main(["evaluate", "--methods", "nearest", "--maps", "alpha", "--data",
                   str(tmp_path / "maps"), "--starts", "2", "--budget", "25", "--top-n", "3",
                   "--out", str(out), "--jobs", "1", "--predictor", "observed"])
    assert rc == 0
    rows = pd.read_csv(out / "episodes.csv")
    assert len(rows) == 2 and rows["steps"].max() <= 25 and (rows["end_reason"] == "budget").all()
    saved = json.loads((out / "config.json").read_text())["config"]
    assert saved["episode"]["budget_steps"] == 25 and saved["scoring"]["top_n"] == 3
    assert saved["data_dir"] == str(tmp_path / "maps") and saved["evaluation"]["starts"] == 2
