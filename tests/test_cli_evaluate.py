"""`python -m mapexrl evaluate` on bad input and on other maps than the KTH ones: one line and
exit code 2 (never a traceback), nothing run; no paper numbers beside a user's maps; the default
output folder is not the committed results."""
import shutil

import pandas as pd
import pytest

from mapexrl import cli
from mapexrl.artifacts import PREDICTOR_WEIGHTS
from mapexrl.config import REPO_ROOT
from mapexrl.generator import generate_floor_plan, write_mapex


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("own_maps")
    plan = generate_floor_plan(21, height_m=13.0, width_m=40.0, map_id="alpha", exterior_doors=0)
    write_mapex(plan, root)
    return root


def evaluate(capsys, *args):
    rc = cli.main(["evaluate", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("args, message", [
    (["--starts", "0"], "starts must be a positive integer"),
    (["--starts", "-1"], "starts must be a positive integer"),
    (["--methods", ""], "--methods is empty"),
    (["--methods", " , "], "--methods is empty"),
    (["--jobs", "0"], "--jobs must be a positive number"),
    (["--methods", "nearest,no_such_rule"], "unknown method 'no_such_rule'"),
    (["--methods", "no_such_pkg.mod:Planner"], "cannot load planner 'no_such_pkg.mod:Planner'"),
    (["--predictor", "no_such_predictor"], "unknown predictor 'no_such_predictor'"),
    (["--maps", ""], "--maps is empty"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, maps_dir, args, message):
    rc, _, err = evaluate(capsys, "--maps", "alpha", "--data", str(maps_dir), "--out",
                          str(tmp_path / "out"), "--predictor", "observed", *args)
    assert rc == 2
    assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "episodes").exists()   # nothing ran


def test_a_map_folder_missing_a_file_is_named(capsys, tmp_path, maps_dir):
    shutil.copytree(maps_dir / "alpha", tmp_path / "maps" / "alpha")
    shutil.copytree(maps_dir / "alpha", tmp_path / "maps" / "half")
    (tmp_path / "maps" / "half" / "valid_space.npy").unlink()
    rc, _, err = evaluate(capsys, "--maps", "*", "--data", str(tmp_path / "maps"),
                          "--out", str(tmp_path / "out"), "--predictor", "observed")
    assert rc == 2 and "half" in err and "valid_space.npy missing" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("damage", ["truncated", "empty", "missing_manifest"])
def test_broken_predictor_weights_name_the_file(capsys, tmp_path, maps_dir, damage):
    weights = tmp_path / "weights"
    shutil.copytree(PREDICTOR_WEIGHTS, weights)
    member = weights / "member_0" / "weights.pt"
    if damage == "truncated":
        member.write_bytes(member.read_bytes()[:2000])
    elif damage == "empty":
        member.write_bytes(b"")
    else:
        (weights / "manifest.json").unlink()
    rc, _, err = evaluate(capsys, "--maps", "alpha", "--data", str(maps_dir), "--methods", "mapex",
                          "--predictor", f"ensemble:{weights}", "--out", str(tmp_path / "out"))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(weights / ("manifest.json" if damage == "missing_manifest" else "member_0/weights.pt")) in err
    assert not (tmp_path / "out" / "episodes").exists()


def test_observed_then_ensemble_into_one_folder(capsys, tmp_path, maps_dir):
    """The second call refuses (one line, nothing run): the folder never holds both."""
    out = tmp_path / "out"
    common = ["--maps", "alpha", "--data", str(maps_dir), "--methods", "nearest", "--starts", "1",
              "--jobs", "1", "--out", str(out)]
    rc, text, _ = evaluate(capsys, *common, "--predictor", "observed")
    assert rc == 0
    command = (out / "command.txt").read_text()
    assert "ran 1 of 1 episodes" in command
    rc, _, err = evaluate(capsys, *common, "--predictor", "ensemble")
    assert rc == 2 and "predictor 'observed' there, 'ensemble' asked" in err
    assert set(pd.read_csv(out / "episodes.csv").predictor) == {"observed"}
    # the same call again runs nothing and keeps the record of the call that ran
    rc, text, _ = evaluate(capsys, *common, "--predictor", "observed")
    assert rc == 0 and "nothing run" in text and (out / "command.txt").read_text() == command


def test_own_maps_get_no_paper_numbers(capsys, tmp_path, maps_dir):
    out = tmp_path / "out"
    rc, text, _ = evaluate(capsys, "--maps", "*", "--data", str(maps_dir), "--methods", "nearest",
                           "--starts", "1", "--jobs", "1", "--out", str(out), "--predictor", "observed")
    assert rc == 0
    md = (out / "table2.md").read_text()
    assert f"1 map(s) from {maps_dir}" in md and "KTH" not in md
    assert "paper" not in md.lower()
    assert pd.read_csv(out / "table2.csv").paper_mean.isna().all()
    assert pd.read_csv(out / "ranking.csv")["paper"].isna().all()


def test_default_out_is_not_the_committed_results():
    out = cli.default_out("ensemble:weights/predictor_ffc")
    assert out.is_relative_to(REPO_ROOT / "work") and "results" not in out.parts
    assert out.name == "ensemble-weights-predictor_ffc"
