import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from mapexrl import evaluation, tables
from mapexrl.config import REPO_ROOT
from mapexrl.generator import generate_floor_plan, write_mapex
from mapexrl.maps import load_map


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("maps")
    for i, name in enumerate(["alpha", "beta"]):
        plan = generate_floor_plan(20 + i, height_m=13.0, width_m=40.0, map_id=name, exterior_doors=0)
        write_mapex(plan, root)
    return root


def run(data_dir, out, methods, n_starts=2, **kw):
    ms = [load_map(n, data_dir) for n in ("alpha", "beta")]
    starts = evaluation.load_eval_starts(ms, n=n_starts, seed=1)
    spec = evaluation.RunSpec(out_dir=str(out), data_dir=str(data_dir), code_version="test")
    return evaluation.evaluate(evaluation.episodes_for(methods, starts, seed=1), spec,
                               n_jobs=2, progress=False, **kw)


def test_runner_rows_files_and_skip(tmp_path, data_dir):
    df = run(data_dir, tmp_path, ["nearest", "random"])
    assert len(df) == 2 * 2 * 2
    for col in ("method", "map", "start_index", "seed", "reward", "reward_user_study", "final_iou",
                "coverage", "distance_m", "steps", "decisions", "wall_time_s", "code_version"):
        assert col in df.columns
    assert (tmp_path / "episodes.csv").exists() and (tmp_path / "config.json").exists()
    ep = evaluation.load_episode(tmp_path, "nearest__alpha__00")
    assert ep["trajectory"].shape[1] == 2 and ep["iou_curve"].shape[1] == 3
    assert len(ep["trajectory"]) == df.query("method == 'nearest' and map == 'alpha' and "
                                             "start_index == 0").steps.iloc[0] + 1
    # same seed for every method on the same episode
    assert df.groupby(["map", "start_index"]).seed.nunique().max() == 1
    mtimes = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "episodes").glob("*.json")}
    df2 = run(data_dir, tmp_path, ["nearest", "random"])
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "episodes").glob("*.json")} == mtimes
    pd.testing.assert_frame_equal(df.reset_index(drop=True), df2.reset_index(drop=True))


def test_resume_after_killed_worker(tmp_path, data_dir):
    marker = data_dir / "beta" / "CRASH"
    marker.write_text("")
    method = "tests.crash_planner:CrashIfMarked"
    try:
        with pytest.raises(Exception):
            run(data_dir, tmp_path, [method], n_starts=3)
    finally:
        marker.unlink()
    done_before = evaluation.finished(tmp_path)
    assert done_before  # the alpha episodes that finished were kept ...
    assert all("__alpha__" in k for k in done_before), done_before  # ... no beta row exists
    # a worker torn down mid-write may leave a half-written temporary file, never a row
    (tmp_path / "episodes" / ".x__alpha__09.npzabc.tmp").write_bytes(b"half")
    mtimes = {k: (tmp_path / "episodes" / f"{k}.json").stat().st_mtime_ns for k in done_before}
    df = run(data_dir, tmp_path, [method], n_starts=3)
    assert len(df) == 6
    assert not list((tmp_path / "episodes").glob(".*.tmp"))  # cleaned up by the rerun
    for k, t in mtimes.items():  # finished episodes were not rerun
        assert (tmp_path / "episodes" / f"{k}.json").stat().st_mtime_ns == t


def test_mean_ci_by_hand():
    x = [1.0, 2.0, 3.0, 4.0]
    mean, ci, n = tables.mean_ci(x)
    s = math.sqrt(sum((v - 2.5) ** 2 for v in x) / 3)
    assert (mean, n) == (2.5, 4)
    assert ci == pytest.approx(3.182446305284263 * s / 2)  # t_{0.975, 3} = 3.1824
    assert math.isnan(tables.mean_ci([5.0])[1])


def test_table2_on_fixed_rows(tmp_path):
    rows = pd.DataFrame({
        "method": ["nearest"] * 4 + ["random"] * 4,
        "map": ["50052750", "50052750", "50015848", "50015848"] * 2,
        "reward": [100.0, 200.0, 0.0, 20.0, 300.0, 310.0, 40.0, 60.0],
        "final_iou": [0.5, 0.6, 0.3, 0.4, 0.7, 0.8, 0.45, 0.55],
    })
    s = tables.summarise(rows)
    r = s[(s.method == "nearest") & (s["map"] == "Map 1") & (s.metric == "reward")].iloc[0]
    assert r["mean"] == 150 and r["n"] == 2
    assert r["ci95"] == pytest.approx(stats.t.ppf(0.975, 1) * np.std([100, 200], ddof=1) / np.sqrt(2))
    assert r["paper_mean"] == 482 and r["paper_ci95"] == 15
    comb = s[(s.method == "random") & (s["map"] == "Combined") & (s.metric == "final_iou")].iloc[0]
    assert comb["mean"] == pytest.approx(0.625) and comb["n"] == 4 and comb["paper_mean"] == 0.78
    assert list(dict.fromkeys(s["map"])) == ["Map 1", "Map 5", "Combined"]
    paths = tables.write_table2(rows, tmp_path)
    md = paths["md"].read_text()
    assert "| Nearest Frontier | 150 ± 635 (*482 ± 15*)" in md
    assert pd.read_csv(paths["csv"]).shape[0] == len(s)


def test_improvements():
    rows = pd.DataFrame({"method": ["mapexrl", "mapex", "nearest"], "map": ["50015848"] * 3,
                         "reward": [120.0, 100.0, 60.0], "final_iou": [0.5, 0.4, 0.3]})
    imp = tables.improvements(tables.summarise(rows)).set_index("comparison")
    assert imp.loc["MapExRL over MapEx, Map 5", "ours_percent"] == pytest.approx(20.0)
    assert imp.loc["MapExRL over Nearest, combined", "ours_percent"] == pytest.approx(100.0)
    assert math.isnan(imp.loc["MapExRL over Random, combined", "ours_percent"])
    assert imp.loc["MapExRL over MapEx, combined", "paper_percent"] == 4.8


def test_fixed_starts_file_is_valid():
    doc = json.loads(evaluation.starts_file().read_text())
    assert doc["version"] == 1 and doc["n_per_map"] == 15
    from mapexrl.maps import split_ids
    assert list(doc["maps"]) == split_ids("test")
    assert all(len(v) == 15 for v in doc["maps"].values())


def test_finished_episodes_of_another_run_are_never_reused(tmp_path, monkeypatch):
    """A finished episode stands for a requested one only when its weights, start, seed,
    predictor, config and library are the same; otherwise the call refuses, or replaces it."""
    from mapexrl.config import configure
    pol = tmp_path / "policies" / "mapexrl"
    pol.mkdir(parents=True)
    (pol / "policy.pt").write_bytes(b"first")
    spec = evaluation.RunSpec(out_dir=str(tmp_path / "out"), policy_dir=str(tmp_path / "policies"),
                              library_sha="lib1")
    cfg = configure()
    ep = evaluation.Episode("mapexrl", "m", 0, (1, 1), 0)
    folder = tmp_path / "out" / "episodes"
    folder.mkdir(parents=True)
    row = {"method": "mapexrl", **evaluation.expected_identity(ep, spec, cfg)}
    (folder / f"{ep.key}.json").write_text(json.dumps(row))
    assert row["policy_sha"] and evaluation.mismatches(tmp_path / "out", [ep], spec, cfg) == []
    # another seed, budget, predictor, library: each is another run
    assert evaluation.mismatches(tmp_path / "out", [evaluation.Episode("mapexrl", "m", 0, (1, 1), 5)],
                                 spec, cfg)[0][1] == "seed"
    assert evaluation.mismatches(tmp_path / "out", [ep], spec, configure(budget=99))[0][1] == "config_sha"
    import dataclasses
    assert evaluation.mismatches(tmp_path / "out", [ep], dataclasses.replace(spec, predictor="ensemble"),
                                 cfg)[0][1] == "predictor"
    assert evaluation.mismatches(tmp_path / "out", [ep], dataclasses.replace(spec, library_sha="lib2"),
                                 cfg)[0][1] == "library_sha"
    # another inference precision of the ensemble is another run (a bf16 CPU gives other episodes)
    ens_spec = dataclasses.replace(spec, predictor="ensemble:" + str(tmp_path / "ens"))
    (folder / f"{ep.key}.json").write_text(json.dumps(
        {"method": "mapexrl", **evaluation.expected_identity(ep, ens_spec, cfg)}))
    assert json.loads((folder / f"{ep.key}.json").read_text())["predictor_precision"] == "fp32"
    assert evaluation.mismatches(tmp_path / "out", [ep], ens_spec, cfg) == []
    monkeypatch.setenv("MAPEXRL_PREDICTOR_PRECISION", "bf16")
    assert evaluation.mismatches(tmp_path / "out", [ep], ens_spec, cfg)[0][1] == "predictor_precision"
    monkeypatch.delenv("MAPEXRL_PREDICTOR_PRECISION")
    assert evaluation.expected_identity(ep, spec, cfg)["predictor_precision"] == ""  # no network
    (folder / f"{ep.key}.json").write_text(json.dumps(row))
    (pol / "policy.pt").write_bytes(b"second")
    assert evaluation.mismatches(tmp_path / "out", [ep], spec, cfg)[0][1] == "policy_sha"
    with pytest.raises(evaluation.RunMismatch, match="policy_sha .* there.*--replace"):
        evaluation.evaluate([ep], spec, cfg, progress=False)
    # rows written before the identities were recorded count as another run
    (folder / f"{ep.key}.json").write_text(json.dumps({"method": "mapexrl"}))
    assert "not recorded" in str(pytest.raises(evaluation.RunMismatch, evaluation.evaluate, [ep],
                                               spec, cfg, progress=False).value)


def test_rerun_with_another_predictor_is_refused_then_replaced(tmp_path, data_dir):
    first = run(data_dir, tmp_path, ["nearest"], n_starts=1)
    assert set(first.predictor) == {"observed"}
    ms = [load_map(n, data_dir) for n in ("alpha", "beta")]
    eps = evaluation.episodes_for(["nearest"], evaluation.load_eval_starts(ms, n=1, seed=1), seed=1)
    spec = evaluation.RunSpec(out_dir=str(tmp_path), predictor="oracle", data_dir=str(data_dir))
    config_before = (tmp_path / "config.json").read_text()
    with pytest.raises(evaluation.RunMismatch, match="predictor 'observed' there, 'oracle' asked"):
        evaluation.evaluate(eps, spec, n_jobs=1, progress=False)
    assert (tmp_path / "config.json").read_text() == config_before  # refused before writing
    df = evaluation.evaluate(eps, spec, n_jobs=1, progress=False, replace=True)
    assert set(df.predictor) == {"oracle"} and df.attrs["n_run"] == 2


def test_a_call_that_runs_nothing_keeps_the_provenance(tmp_path, data_dir):
    run(data_dir, tmp_path, ["nearest"], n_starts=1)
    files = ("config.json", "episodes.csv")
    mtimes = {f: (tmp_path / f).stat().st_mtime_ns for f in files}
    assert oct((tmp_path / "config.json").stat().st_mode & 0o777) == "0o644"
    df = run(data_dir, tmp_path, ["nearest"], n_starts=1)
    assert df.attrs["n_run"] == 0
    assert {f: (tmp_path / f).stat().st_mtime_ns for f in files} == mtimes
    log = tmp_path / "command.txt"
    assert evaluation.log_invocation(log, "first", 2, 2, 80.0)
    assert not evaluation.log_invocation(log, "again", 0, 2, 0.1)
    assert evaluation.log_invocation(log, "top-up", 1, 3, 5.0)
    text = log.read_text()
    assert "first" in text and "wall time 80.0 s" in text and "top-up" in text and "again" not in text
    assert evaluation.log_invocation(log, "fresh", 3, 3, 9.0)
    assert "first" not in log.read_text()


def test_held_out_tags_follow_the_map_building(tmp_path, monkeypatch):
    """An episode with the held-out predictor depends on its own building's ensemble only."""
    from mapexrl import artifacts
    monkeypatch.setattr(artifacts, "HELD_OUT_ROOT", tmp_path)
    for b in ("50052748", "50015847"):
        (tmp_path / b).mkdir()
        (tmp_path / b / "manifest.json").write_text(b)
    spec = evaluation.RunSpec(out_dir=str(tmp_path / "out"), predictor="ensemble_held_out")
    a, b = (evaluation.weights_tags("mapex", spec, m)["predictor_sha"] for m in ("50052750", "50015848"))
    assert a and b and a != b
    (tmp_path / "50015847" / "manifest.json").write_text("retrained")
    assert evaluation.weights_tags("mapex", spec, "50052750")["predictor_sha"] == a
    assert evaluation.weights_tags("mapex", spec, "50015848")["predictor_sha"] != b


def test_episode_seeds_depend_on_map_and_start_only():
    """A subset of the maps, or another order, leaves every episode's seed as it was."""
    starts = {"alpha": [(1, 1), (2, 2)], "beta": [(3, 3)], "gamma": [(4, 4), (5, 5)]}
    full = {(e.method, e.map_id, e.start_index): e.seed
            for e in evaluation.episodes_for(["random", "nearest"], starts, seed=7)}
    subset = evaluation.episodes_for(["random"], {"gamma": starts["gamma"], "alpha": starts["alpha"]},
                                     seed=7)
    assert all(full[(e.method, e.map_id, e.start_index)] == e.seed for e in subset)
    assert full[("random", "gamma", 1)] == full[("nearest", "gamma", 1)]
    assert len(set(full.values())) == 5  # one seed per (map, start)
    assert evaluation.episode_seed(8, "gamma", 1) != full[("random", "gamma", 1)]


def test_library_hash_ignores_documentation(tmp_path):
    from mapexrl.artifacts import code_sha
    a, b, c = (tmp_path / n for n in ("a.py", "b.py", "c.py"))
    a.write_text('"""Doc."""\nimport os\n\n\ndef f(x):\n    """What f does."""\n    return x + 1  # one\n')
    b.write_text('"""Another doc."""\nimport os\n\ndef f(x):\n    return x + 1\n')
    c.write_text('"""Doc."""\nimport os\n\n\ndef f(x):\n    """What f does."""\n    return x + 2\n')
    assert code_sha(a) == code_sha(b) != code_sha(c)


def test_library_hash_covers_what_an_episode_runs_and_nothing_else(monkeypatch):
    """library_sha reads the import closure of the evaluation (and the class a policy file names
    by pickle): an edit of the simulator or of a policy's network reruns the episodes, an edit of
    the reports, the pipeline or the training loop does not (session 27)."""
    import pickletools
    import zipfile
    from mapexrl import artifacts
    from mapexrl.rl.checkpoints import MOVED_CLASSES
    closure = artifacts.module_closure(artifacts.EPISODE_MODULES)
    assert {"mapexrl.simulator", "mapexrl.lidar", "mapexrl.planners", "mapexrl.rl.agents",
            "mapexrl.rl.plus_nets", "mapexrl.prediction.ensemble", "mapexrl.rl.extractor"} <= closure
    assert not {"mapexrl.reports", "mapexrl.effects", "mapexrl.pipeline", "mapexrl.rl.training",
                "mapexrl.cli"} & closure
    # every mapexrl class a committed SB3 policy file unpickles is in the closure
    for variant in ("mapexrl", "no_pred", "motion_primitive"):
        with zipfile.ZipFile(REPO_ROOT / "weights" / "policies" / variant / "policy.pt") as z:
            pkl = z.read(next(n for n in z.namelist() if n.endswith("data.pkl")))
        # torch writes pickle protocol 2: a class is a GLOBAL "module name"
        classes = {tuple(a.split()) for op, a, _ in pickletools.genops(pkl) if op.name == "GLOBAL"}
        named = {MOVED_CLASSES.get(c, c[0]) for c in classes if c[0].startswith("mapexrl")}
        assert named and named <= closure, (variant, named - closure)

    before = artifacts.library_sha()
    real = artifacts.code_sha

    def edited(target):
        return lambda path: "edited" if Path(path).name == target else real(path)

    monkeypatch.setattr(artifacts, "code_sha", edited("reports.py"))
    assert artifacts.library_sha() == before
    monkeypatch.setattr(artifacts, "code_sha", edited("simulator.py"))
    assert artifacts.library_sha() != before
    monkeypatch.setattr(artifacts, "code_sha", edited("extractor.py"))
    assert artifacts.library_sha() != before
