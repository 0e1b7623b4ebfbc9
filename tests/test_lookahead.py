"""The lookahead probe (issues 14/15): imagined maps, the imagined simulator's agreement with the
real one on the true walls, the scores, and the replay of collected episodes."""
import json

import numpy as np
import pytest

from mapexrl import lookahead as la
from mapexrl.grid import OCCUPIED, UNKNOWN
from mapexrl.maps import sample_starts
from mapexrl.planners import best_utility_frontier
from mapexrl.rl import plus_rollout as ro
from mapexrl.simulator import Simulator
from tests.conftest import informative_double


@pytest.fixture
def sim(small_map):
    s = Simulator(small_map, informative_double(small_map))
    s.reset(tuple(sample_starts(small_map, 3, seed=4)[0]))
    return s


def test_imagined_maps_keep_what_was_observed(small_map):
    from dataclasses import replace
    from mapexrl.config import Config
    from mapexrl.predictors import FixedPredictor
    # a predictor that knows the walls (0.9 on them): the predicted map holds unknown walls (its
    # IoU would end the episode at once: no IoU stop here)
    cfg = Config()
    sim = Simulator(small_map, FixedPredictor(small_map.ground_truth * 0.9),
                    replace(cfg, episode=replace(cfg.episode, iou_stop=2.0)))
    sim.reset(tuple(sample_starts(small_map, 3, seed=4)[0]))
    d = sim.decide()
    truth = la.imagined_walls(sim, d, "truth")
    assert truth is sim.map.ground_truth
    optimistic = la.imagined_walls(sim, d, "optimistic")
    np.testing.assert_array_equal(optimistic, sim.observed == OCCUPIED)
    predicted = la.imagined_walls(sim, d, "predicted")
    unknown = sim.observed == UNKNOWN
    np.testing.assert_array_equal(predicted[~unknown], optimistic[~unknown])
    np.testing.assert_array_equal(predicted[unknown], d.mean[unknown] >= sim.predictor.plain_cut)
    assert predicted[unknown].any() and not predicted[unknown].all()
    confident = la.imagined_walls(sim, d, "confident")
    np.testing.assert_array_equal(confident[~unknown], optimistic[~unknown])
    np.testing.assert_array_equal(confident[unknown], d.mean[unknown] >= la.CONFIDENT_WALL)
    assert confident[unknown].sum() <= predicted[unknown].sum()
    with pytest.raises(ValueError, match="imagined map"):
        la.imagined_walls(sim, d, "dream")


def test_on_the_true_walls_the_imagined_drive_is_the_real_one(sim):
    d = sim.decide()
    isim = la.ImaginedSimulator(sim)
    isim.imagine(la.imagined_walls(sim, d, "truth"))
    state = ro.snapshot(sim)
    for k in np.flatnonzero(d.candidate)[:3]:
        isim.copy_state()
        isim.drive(d, int(k))
        ro.restore(sim, state)
        sim.drive(d, int(k))
        np.testing.assert_array_equal(isim.observed, sim.observed)
        assert isim.pose == sim.pose and isim.steps == sim.steps
        ro.restore(sim, state)
    # the imagined episode never changes the real one
    np.testing.assert_array_equal(sim.observed, state["observed"])


def test_lookahead_scores_are_cells_revealed_per_step(sim):
    d = sim.decide()
    isim = la.ImaginedSimulator(sim)
    isim.imagine(la.imagined_walls(sim, d, "truth"))
    ks = np.flatnonzero(d.candidate)[:4]
    scores = la.lookahead_scores(isim, d, ks, horizon=2)
    assert scores.shape == (len(ks), 2) and (scores >= 0).all() and scores[:, 0].max() > 0
    # the first column by hand, for the first frontier
    state = ro.snapshot(sim)
    known, steps = int((sim.observed != UNKNOWN).sum()), sim.steps
    sim.drive(d, int(ks[0]))
    assert scores[0, 0] == pytest.approx(((sim.observed != UNKNOWN).sum() - known) / (sim.steps - steps))
    # the second: one more rule decision after it
    d2 = sim.decide()
    sim.drive(d2, best_utility_frontier(d2))
    assert scores[0, 1] == pytest.approx(((sim.observed != UNKNOWN).sum() - known) / (sim.steps - steps))
    ro.restore(sim, state)


def test_probe_replays_collected_episodes_and_tabulates(tmp_path):
    cfg = ro.PROFILES["smoke"]
    ro.collect(tmp_path / "data", cfg, progress=False)
    md = la.probe([tmp_path / "data"], tmp_path / "out", la.ProbeConfig(horizon=2), progress=False)
    info = json.loads((tmp_path / "out" / "probe.json").read_text())
    names = [r["score"] for r in info["table"]]
    assert names[0] == "utility" and names[-1] == "oracle (best G)"
    assert "predicted, 2 decision(s)" in names
    # the rule is the best-utility frontier: its one-step gain is 0 by definition
    assert info["table"][0]["one_step_gain"] == 0.0
    assert info["table"][-1]["one_step_gain"] >= max(r["one_step_gain"] for r in info["table"])
    assert "| utility |" in md.read_text()
    # resumable: a second run reads the finished episodes and writes the same table
    again = la.probe([tmp_path / "data"], tmp_path / "out", la.ProbeConfig(horizon=2), progress=False)
    assert json.loads((tmp_path / "out" / "probe.json").read_text())["table"] == info["table"]
    assert again.read_text() == md.read_text()


def test_error_weighted_lookahead(sim):
    """Weights 1 on the unknown give the plain optimistic scores; the planner takes the best
    error-weighted score; the weights are the chance that the prediction is wrong."""
    from mapexrl.grid import UNKNOWN
    from mapexrl.rl.slots import SLOTS, union_slots
    d = sim.decide()
    ks = union_slots(d, sim.cfg, SLOTS["no_pred_plus"]).index
    ks = ks[ks >= 0]
    isim = la.ImaginedSimulator(sim)
    isim.imagine(la.imagined_walls(sim, d, "optimistic"))
    ones = (sim.observed == UNKNOWN).astype(np.float64)
    plain = la.lookahead_scores(isim, d, ks, 1)[:, 0]
    assert np.array_equal(la.weighted_lookahead_scores(isim, d, ks, ones), plain)
    w = la.error_weights(sim, d)
    t = sim.predictor.plain_cut
    unknown = sim.observed == UNKNOWN
    assert np.all(w[~unknown] == 0) and np.all((w >= 0) & (w <= max(t, 1 - t) + 1e-6))
    wall = unknown & (d.mean >= t)
    assert np.allclose(w[wall], 1 - d.mean[wall]) and np.allclose(w[unknown & ~wall], d.mean[unknown & ~wall])
    planner = la.ErrorLookaheadPlanner()
    scores = la.weighted_lookahead_scores(isim, d, ks, w)
    assert planner.choose(d) == ks[int(np.argmax(scores))] and planner.uses_prediction
    assert planner.name == "lookahead_error_1"
    assert sim.observed[unknown].size and np.array_equal(sim.observed == UNKNOWN, unknown)  # real map untouched


def test_a_replay_that_leaves_the_collected_episode_is_an_error(tmp_path):
    cfg = ro.PROFILES["smoke"]
    ro.collect(tmp_path / "data", cfg, progress=False)
    f = tmp_path / "data" / "episode_0000.npz"
    z = dict(np.load(f))
    z["slots_n"] = z["slots_n"] + 1.0
    np.savez(f, **z)
    with pytest.raises(RuntimeError, match="left the collected episode at decision 0"):
        la.probe([tmp_path / "data"], tmp_path / "out", la.ProbeConfig(horizon=1), progress=False)
    assert la.main(["--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2


def test_lookahead_planner_takes_the_best_scored_frontier(sim):
    from mapexrl.rl.slots import SLOTS, union_slots
    d = sim.decide()
    planner = la.LookaheadPlanner("truth", 1)
    k = planner.choose(d)
    ks = union_slots(d, sim.cfg, SLOTS["no_pred_plus"]).index
    ks = ks[ks >= 0]
    isim = la.ImaginedSimulator(sim)
    isim.imagine(sim.map.ground_truth)
    scores = la.lookahead_scores(isim, d, ks, 1)[:, 0]
    assert k == ks[int(np.argmax(scores))] and d.candidate[k]
    assert planner.name == "lookahead_truth_1" and not planner.uses_prediction
    assert la.LookaheadPlanner("predicted", 2).uses_prediction
    # blend: the mean of the predicted and the optimistic scores
    mean = np.zeros(len(ks))
    for kind in ("predicted", "optimistic"):
        isim.imagine(la.imagined_walls(sim, d, kind))
        mean += la.lookahead_scores(isim, d, ks, 1)[:, 0] / 2
    assert la.LookaheadPlanner("blend", 1).choose(d) == ks[int(np.argmax(mean))]
    with pytest.raises(ValueError, match="kind"):
        la.LookaheadPlanner("dream")
    with pytest.raises(ValueError, match="horizon"):
        la.LookaheadPlanner("truth", 0)


def test_validation_refuses_evaluation_plans_and_bad_ranges(tmp_path, capsys):
    from mapexrl.rl.plus import GENERATED_EVAL_SEEDS
    s = GENERATED_EVAL_SEEDS.start
    with pytest.raises(ValueError, match="test or evaluation maps"):
        la.validate_planners(["optimistic"], [1], tmp_path, 1, plans=range(s, s + 1), progress=False)
    assert la.main(["--validate", "1", "--plans", "12", "--out", str(tmp_path)]) == 2
    assert "expected A-B" in capsys.readouterr().err


def test_test_start_runs_are_resumable_rows_of_the_planner(tmp_path, monkeypatch, small_map):
    from mapexrl.planners import run_episode
    start = tuple(int(v) for v in sample_starts(small_map, 1, seed=5)[0])
    table = tmp_path / "episodes.csv"
    table.write_text("method,map,paper_name,start_index,start_row,start_col,reward\n"
                     f"utility_greedy,{small_map.map_id},Map 9,0,{start[0]},{start[1]},100.0\n"
                     f"mapex,{small_map.map_id},Map 9,0,{start[0]},{start[1]},50.0\n")
    monkeypatch.setattr(la, "TABLE_EPISODES", table)
    monkeypatch.setattr(la, "_table_map", lambda map_id, data_dir: small_map)
    monkeypatch.setattr(la, "make_predictor", lambda name, m: informative_double(m))
    out = la.evaluate_on_table_starts("optimistic", 1, tmp_path / "runs", progress=False)
    (row_file,) = out.glob("*.json")
    row = json.loads(row_file.read_text())
    expected = run_episode(Simulator(small_map, informative_double(small_map)),
                           la.LookaheadPlanner("optimistic", 1), start)["reward"]
    assert row["reward"] == pytest.approx(expected) and row["method"] == "lookahead_optimistic_1"
    stamp = row_file.stat().st_mtime_ns
    la.evaluate_on_table_starts("optimistic", 1, tmp_path / "runs", progress=False)
    assert row_file.stat().st_mtime_ns == stamp   # a finished episode is not run again
    md = la.paired_table([out], tmp_path / "paired.md", against=("utility_greedy", "mapex")).read_text()
    line = [l for l in md.splitlines() if l.startswith("| lookahead_optimistic_1")][0]
    assert f"{row['reward'] - 100.0:+.1f} ± " in line and f"{row['reward'] - 50.0:+.1f} ± " in line
    assert "Map 9" in line
    with pytest.raises(FileNotFoundError, match="no evaluated episodes"):
        la.paired_table([tmp_path / "nothing"], tmp_path / "p.md")
    # a reference that the table lacks comes from the folders' own rows
    md = la.paired_table([out], tmp_path / "self.md", against=("lookahead_optimistic_1",)).read_text()
    assert "| lookahead_optimistic_1 | 1 |" in md and "+0.0 ± " in md
    with pytest.raises(ValueError, match="no episodes of \\['nearest'\\]"):
        la.paired_table([out], tmp_path / "p.md", against=("nearest",))


def test_table_maps_are_generated_plans_by_seed_or_kth_maps(monkeypatch):
    from mapexrl.sources import generated_map
    m = la._table_map("gen_70000", None)
    np.testing.assert_array_equal(m.ground_truth, generated_map(70000).ground_truth)
    monkeypatch.setattr(la, "_map", lambda map_id, data_dir: ("kth", map_id, data_dir))
    assert la._table_map("50052750", "/maps") == ("kth", "50052750", "/maps")


def test_a_lookahead_episode_is_reproducible_and_leaves_no_trace_in_the_real_world(small_map):
    from mapexrl.planners import run_episode
    start = tuple(int(v) for v in sample_starts(small_map, 1, seed=6)[0])
    runs = []
    for _ in range(2):
        sim = Simulator(small_map, informative_double(small_map))
        summary = run_episode(sim, la.LookaheadPlanner("predicted", 2), start)
        runs.append((summary["reward"], np.asarray(sim.log.trajectory), sim.observed.copy()))
        # the real simulator's world is the real map (the imagined one never replaces it)
        assert sim.map is small_map
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


def test_held_out_building_validation_pairs_every_planner_per_start_and_resumes(
        tmp_path, monkeypatch, small_map):
    from types import SimpleNamespace
    from mapexrl.planners import UtilityGreedy, run_episode
    monkeypatch.setattr(la, "maps_for", lambda split, data_dir, allow_generated: (
        SimpleNamespace(maps=[small_map]) if split == "train" and not allow_generated else None))
    asked = []
    monkeypatch.setattr(la, "predictor_factory",
                        lambda name: asked.append(name) or informative_double)
    md = la.validate_held_out_buildings(["optimistic"], [1], tmp_path, starts_per_map=2,
                                        progress=False)
    assert asked == [la.HELD_OUT_PREDICTOR]
    info = json.loads((tmp_path / "validation.json").read_text())
    starts = la.draw_eval_starts([small_map], 2, la.VALIDATION_STARTS_SEED)[small_map.map_id]
    for name, planner in [("rule", UtilityGreedy()), ("lookahead_optimistic_1", la.LookaheadPlanner("optimistic", 1))]:
        want = [run_episode(Simulator(small_map, informative_double(small_map)), planner,
                            tuple(int(v) for v in c))["reward"] for c in starts]
        assert info["rewards"][name] == pytest.approx(want)
    diff = np.mean(np.subtract(info["rewards"]["lookahead_optimistic_1"], info["rewards"]["rule"]))
    assert info["minus_rule_per_map"][small_map.map_id]["lookahead_optimistic_1"] == pytest.approx(diff)
    assert f"{diff:+.1f} ± " in md.read_text()
    files = sorted((tmp_path / "episodes").glob("*.json"))
    assert len(files) == 2
    stamps = [f.stat().st_mtime_ns for f in files]
    la.validate_held_out_buildings(["optimistic"], [1], tmp_path, starts_per_map=2, progress=False)
    assert [f.stat().st_mtime_ns for f in files] == stamps   # finished starts are not rerun
    # a newly asked planner runs from every start; what was run is kept
    la.validate_held_out_buildings(["optimistic", "confident"], [1], tmp_path, starts_per_map=2,
                                   progress=False)
    la.validate_held_out_buildings(["optimistic", "confident"], [1], tmp_path, starts_per_map=2,
                                   progress=False, methods=["nearest"])
    again = json.loads((tmp_path / "validation.json").read_text())
    assert set(again["rewards"]) == {"rule", "lookahead_optimistic_1", "lookahead_confident_1",
                                     "nearest"}
    from mapexrl.registry import make_planner
    assert again["rewards"]["nearest"] == pytest.approx(
        [run_episode(Simulator(small_map, informative_double(small_map)), make_planner("nearest"),
                     tuple(int(v) for v in c))["reward"] for c in starts])
    (tmp_path / "other").mkdir()
    with pytest.raises(ValueError, match="use another --out"):
        la.validate_held_out_buildings(["optimistic"], [1], tmp_path, starts_per_map=2,
                                       progress=False, held_out_root=tmp_path / "other")
    with pytest.raises(ValueError, match="already among"):
        la.lookahead_planners(["optimistic"], [1], ["utility_greedy"])
    assert again["rewards"]["rule"] == info["rewards"]["rule"]
    assert again["cpu_s"]["rule"] == info["cpu_s"]["rule"]


def test_held_out_building_validation_refuses_test_maps_and_plans(tmp_path, monkeypatch, capsys):
    from types import SimpleNamespace
    from mapexrl.maps import split_ids
    test_map = SimpleNamespace(map_id=split_ids("test")[0])
    monkeypatch.setattr(la, "maps_for", lambda *a, **k: SimpleNamespace(maps=[test_map]))
    with pytest.raises(ValueError, match="test or evaluation maps"):
        la.validate_held_out_buildings(["optimistic"], [1], tmp_path, progress=False)
    assert la.main(["--validate", "1", "--held-out-buildings", "--plans", "1-2",
                    "--out", str(tmp_path)]) == 2
    assert "exclude each other" in capsys.readouterr().err
