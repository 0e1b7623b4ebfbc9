"""MapExRL+ (lookahead) / No-Pred+ (lookahead) (issue 15, session 14): the lookahead slot
features, the lookahead teacher, training, resumption and the exported planners."""
import json

import numpy as np
import pytest
import torch

from mapexrl.imagined import ImaginedSimulator, imagined_walls, lookahead_scores
from mapexrl.maps import sample_starts
from mapexrl.planners import UtilityGreedy, run_episode
from mapexrl.predictors import FixedPredictor, fixed_test_double
from mapexrl.rl import plus
from mapexrl.rl import plus_lookahead as pl
from mapexrl.rl.slots import SLOT_FEATURES, plus_observation
from mapexrl.simulator import Simulator
from tests.test_plus import assert_replays_alike, tiny_cfg


def walls_double(m):
    """A predictor whose mean is 0.9 on the true walls of the map's right third (elsewhere 0):
    its predicted imagined map differs from the optimistic one, and its IoU stays low enough
    for the episode to go on."""
    var = fixed_test_double(m).variance
    mean = m.ground_truth.astype(np.float32) * 0.9
    mean[:, : 2 * m.shape[1] // 3] = 0.0
    return FixedPredictor(mean, var)


def test_features_are_the_imagined_scores_of_the_slots(small_map):
    sim = Simulator(small_map, walls_double(small_map))
    start = sample_starts(small_map, 1, seed=4)[0]
    sim.reset(start)
    d = sim.decide()
    feats = pl.LookaheadFeatures()
    checked = 0
    while d is not None and checked < 3:
        for use_prediction in (True, False):
            obs, s = pl.lookahead_observation(d, feats, sim.cfg, use_prediction)
            base, s0 = plus_observation(d, sim.cfg, use_prediction)
            np.testing.assert_array_equal(s.index, s0.index)
            assert obs["slots"].shape == (len(s.index), len(pl.FEATURES))
            np.testing.assert_array_equal(obs["slots"][:, :len(SLOT_FEATURES)], base["slots"])
            raw = feats.raw(d, s.index, use_prediction)
            ok = s.index >= 0
            isim = ImaginedSimulator(sim)  # a fresh imagined world gives the same scores
            for j, kind in enumerate(pl.LOOKAHEAD_KINDS):
                if kind == "predicted" and not use_prediction:
                    assert not raw[:, j].any()
                    continue
                isim.imagine(imagined_walls(sim, d, kind))
                np.testing.assert_array_equal(raw[ok, j], lookahead_scores(isim, d, s.index[ok], 1)[:, 0])
            assert not raw[~ok].any()
            extra = obs["slots"][:, len(SLOT_FEATURES):]
            for j in range(extra.shape[1]):
                if raw[:, j].max() > 0:
                    assert extra[:, j].max() == pytest.approx(1.0)
                    np.testing.assert_allclose(extra[:, j], raw[:, j] / raw[:, j].max(), rtol=1e-6)
        checked += 1
        sim.drive(d, UtilityGreedy().choose(d))
        d = sim.decide()
    assert checked == 3


def test_features_leave_the_real_episode_unchanged(small_map):
    start = sample_starts(small_map, 1, seed=5)[0]
    feats = pl.LookaheadFeatures()

    class Probing(UtilityGreedy):
        def choose(self, decision):
            pl.lookahead_observation(decision, feats, decision.sim.cfg, True)
            return super().choose(decision)

    sim = Simulator(small_map, walls_double(small_map))
    a = run_episode(sim, UtilityGreedy(), start)
    traj = list(sim.log.trajectory)
    b = run_episode(sim, Probing(), start)
    assert a["reward"] == b["reward"] and list(sim.log.trajectory) == traj


def test_cached_scans_give_the_plain_lidars_scores(small_map):
    from mapexrl.imagined import CachedLidar
    sim = Simulator(small_map, walls_double(small_map))
    sim.reset(sample_starts(small_map, 1, seed=6)[0])
    d = sim.decide()
    cached, plain = ImaginedSimulator(sim), ImaginedSimulator(sim)
    plain.lidar = plain.lidar.lidar   # the kernel's own LiDAR, no cache
    assert isinstance(cached.lidar, CachedLidar) and not isinstance(plain.lidar, CachedLidar)
    decisions = 0
    while d is not None and decisions < 4:
        ks = np.flatnonzero(d.candidate)
        for kind in ("optimistic", "predicted"):
            for isim in (cached, plain):
                isim.imagine(imagined_walls(sim, d, kind))
            np.testing.assert_array_equal(lookahead_scores(cached, d, ks, 2),
                                          lookahead_scores(plain, d, ks, 2))
            np.testing.assert_array_equal(cached.observed, plain.observed)
        sim.drive(d, UtilityGreedy().choose(d))
        d = sim.decide()
        decisions += 1
    assert decisions == 4 and cached.lidar.repeats > 0


def test_relative_and_teacher_choice():
    raw = np.array([[2.0, 0.0], [4.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(pl.relative(raw), [[0.5, 0], [1, 0], [0, 0]])
    obs = {"slots": np.zeros((4, len(pl.FEATURES)), np.float32), "valid": np.float32([1, 1, 1, 0])}
    col = pl.FEATURES.index("lookahead_optimistic")
    obs["slots"][:, col] = [0.5, 1.0, 0.2, 9.0]  # slot 3 is padding: never chosen
    assert pl.teacher_choice(obs, 0, "lookahead_optimistic") == 1
    assert pl.teacher_choice(obs, 0, "utility") == 0
    obs["slots"][0, col] = 1.0  # a tie: the rule's slot
    assert pl.teacher_choice(obs, 0, "lookahead_optimistic") == 0
    assert pl.teacher_choice(obs, 2, "lookahead_optimistic") in (0, 1)
    with pytest.raises(ValueError, match="teacher"):
        pl.teacher_choice(obs, 0, "oracle")
    with pytest.raises(ValueError, match="teacher"):
        plus.train_plus("no_pred_plus", "/nonexistent", tiny_cfg(teacher="lookahead_optimistic"))


def _weights(path):
    return torch.load(path, weights_only=False)["weights"]


def test_lookahead_run_clones_its_teacher_resumes_and_exports(tmp_path, small_map, monkeypatch):
    cfg = tiny_cfg(lookahead=True, teacher="lookahead_optimistic", total_decisions=24,
                   seed_decisions=12, validate_every=12, validation_starts=1)
    a = plus.train_plus("no_pred_plus", tmp_path / "a", cfg, progress=False)
    b_dir = tmp_path / "b"
    plus.train_plus("no_pred_plus", b_dir, cfg, progress=False, stop_after_episodes=2)
    b = plus.train_plus("no_pred_plus", b_dir, cfg, progress=False)
    wa, wb = _weights(a), _weights(b)
    assert all(torch.equal(wa["actor"][k], wb["actor"][k]) for k in wa["actor"])
    assert (b_dir / "train_log.jsonl").read_text() == (tmp_path / "a" / "train_log.jsonl").read_text()
    # the seeded transitions hold the teacher's slot: the best optimistic score on offer
    st = torch.load(tmp_path / "a" / "checkpoint" / "state.pt", weights_only=False)["buffer"]
    col = pl.FEATURES.index("lookahead_optimistic")
    obs_slots, obs_valid = st["obs"]["slots"], st["obs"]["valid"]
    assert obs_slots.shape[-1] == len(pl.FEATURES)
    seeded = np.flatnonzero(st["seeded"])
    assert len(seeded) > 0
    greedy = 0
    for t in seeded:
        o = st["obs_idx"][t]
        score = np.where(obs_valid[o] > 0.5, obs_slots[o][:, col], -np.inf)
        greedy += score[st["rule_slot"][t]] == score.max()
    assert greedy == len(seeded)
    # its file is its own format: the lookahead planner reads it, MapExRL+'s loader refuses it
    saved = torch.load(a, weights_only=False)
    assert saved["format"] == pl.FORMAT and saved["teacher"] == "lookahead_optimistic"
    assert a.stat().st_size < 3e6
    from mapexrl.rl.plus_agents import load_plus_policy
    with pytest.raises(ValueError, match="not a MapExRL\\+ policy"):
        load_plus_policy(a)
    with pytest.raises(ValueError, match="a policy of no_pred_plus"):
        pl.MapExRLPlusLookaheadPlanner(a)
    planner = pl.NoPredPlusLookaheadPlanner(a)
    start = sample_starts(small_map, 1, seed=2)[0]
    s1 = assert_replays_alike(Simulator(small_map, walls_double(small_map)), planner, start)
    run = json.loads((tmp_path / "a" / "run.json").read_text())
    assert run["config"]["teacher"] == "lookahead_optimistic" and run["validations"]
    from mapexrl.rl import plus_summary
    head = plus_summary.run_table(tmp_path / "a")
    assert "lookahead features" in head and "teacher (lookahead_optimistic" in head
    # the evaluation CLI's custom-method path runs it from a table's starts, with its file hash
    from mapexrl import artifacts
    from mapexrl import lookahead as la
    name = "mapexrl.rl.plus_lookahead:NoPredPlusLookaheadPlanner"
    (tmp_path / "policies" / "no_pred_plus_lookahead").mkdir(parents=True)
    policy = tmp_path / "policies" / "no_pred_plus_lookahead" / "policy.pt"
    policy.write_bytes(a.read_bytes())
    monkeypatch.setattr(pl, "POLICY_ROOT", tmp_path / "policies")
    assert list(la.lookahead_planners([], [1], [name])) == ["rule", "no_pred_plus_lookahead"]
    table = tmp_path / "episodes.csv"
    table.write_text("method,map,paper_name,start_index,start_row,start_col,reward\n"
                     f"utility_greedy,{small_map.map_id},Map 9,0,{start[0]},{start[1]},100.0\n")
    monkeypatch.setattr(la, "_table_map", lambda map_id, data_dir: small_map)
    monkeypatch.setattr(la, "make_predictor", lambda n, m: walls_double(m))
    out = la.evaluate_on_table_starts(None, None, tmp_path / "runs", table=table, method=name,
                                      progress=False)
    (row_file,) = out.glob("*.json")
    row = json.loads(row_file.read_text())
    assert row["method"] == "no_pred_plus_lookahead" and row["reward"] == pytest.approx(s1["reward"])
    assert row["policy_sha"] == artifacts.content_sha([policy]) != ""
    policy.write_bytes(altered_policy_bytes(tmp_path / "b"))  # another policy file: its rows are not mixed in
    with pytest.raises(ValueError, match="another policy file"):
        la.evaluate_on_table_starts(None, None, tmp_path / "runs", table=table, method=name,
                                    progress=False)


def altered_policy_bytes(run_dir):
    """A policy file's bytes with one weight changed."""
    saved = torch.load(run_dir / "policy.pt", weights_only=False)
    w = saved["weights"]["actor"]
    k = next(iter(w))
    w[k] = w[k] + 1.0
    import io
    buf = io.BytesIO()
    torch.save(saved, buf)
    return buf.getvalue()


def test_held_out_kth_predictor_names(monkeypatch, small_map):
    seen = []
    monkeypatch.setattr(plus, "make_predictor", lambda name, m: seen.append(name) or name)
    factory = plus.plus_predictor_factory(plus.HELD_OUT_KTH)
    kth = type("M", (), {"map_id": "50052751"})()  # a training floor of building 50052748
    assert factory(small_map) == "ensemble" and factory(kth) == "ensemble_held_out"
    assert plus.plus_predictor_factory("observed")(small_map).name == "observed"
    with pytest.raises(ValueError, match="unknown predictor"):
        plus.plus_predictor_factory("dream")
    assert plus.PROFILES["lookahead"].predictor == plus.HELD_OUT_KTH


def test_missing_lookahead_policy_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no trained policy"):
        pl.MapExRLPlusLookaheadPlanner(tmp_path / "policy.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a policy")
    with pytest.raises(ValueError, match="not a MapExRL\\+ \\(lookahead\\) policy"):
        pl.MapExRLPlusLookaheadPlanner(tmp_path / "junk.pt")
