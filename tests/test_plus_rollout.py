"""MapExRL+ (rollout), issue 15: simulator snapshots, exact rollout returns, the collected data
set, the advantage fit, the exported planner, resumption and clear errors."""
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mapexrl.maps import sample_starts
from mapexrl.planners import UtilityGreedy, best_utility_frontier, run_episode
from mapexrl.rl import plus_rollout as ro
from mapexrl.rl.plus_agents import MapExRLPlusPlanner
from mapexrl.rl.plus_nets import SlotQNet
from mapexrl.rl.slots import SLOT_FEATURES
from mapexrl.simulator import Simulator
from tests.conftest import informative_double

SMALL = dict(cnn_channels=(4, 4, 4), map_features=8, hidden=(32, 32))


@pytest.fixture
def sim(small_map):
    return Simulator(small_map, informative_double(small_map))


def start_of(small_map, i=0):
    return tuple(sample_starts(small_map, 3, seed=4)[i])


def finish_with_rule(sim, d=None):
    d = sim.decide() if d is None else d
    while d is not None:
        sim.drive(d, best_utility_frontier(d))
        d = sim.decide()
    return sim.reward


def test_restored_snapshot_replays_the_same_episode(sim, small_map):
    sim.reset(start_of(small_map))
    for _ in range(2):
        d = sim.decide()
        sim.drive(d, best_utility_frontier(d))
    state = ro.snapshot(sim)
    first, observed, pose = finish_with_rule(sim), sim.observed.copy(), sim.pose
    for _ in range(2):  # a snapshot stays reusable
        ro.restore(sim, state)
        assert not sim.done and sim.decisions == 2
        assert finish_with_rule(sim) == first
        np.testing.assert_array_equal(sim.observed, observed)
        assert sim.pose == pose


def test_rollout_of_the_rules_frontier_is_the_rule_episode(sim, small_map):
    start = start_of(small_map, 1)
    sim.reset(start)
    reward = finish_with_rule(sim)
    sim.reset(start)
    d = sim.decide()
    before = ro.snapshot(sim)
    ks = np.flatnonzero(d.candidate)[:4].tolist() + [best_utility_frontier(d)]
    G = ro.rollout_returns(sim, d, ks)
    assert G[best_utility_frontier(d)] == reward
    assert len({round(g, 6) for g in G.values()}) > 1  # the frontiers do differ
    # the simulator is back at the decision, and driving on from it is unaffected
    assert sim.pose == before["pose"] and sim.remaining_budget == before["remaining_budget"]
    np.testing.assert_array_equal(sim.observed, before["observed"])
    sim.drive(d, best_utility_frontier(d))
    assert finish_with_rule(sim) == reward


def test_rollout_predictor_takes_the_first_members_only():
    ens = SimpleNamespace(members=["a", "b", "c"], wall_threshold=0.35)
    light = ro.rollout_predictor(ens, 1)
    assert light.members == ["a"] and light.wall_threshold == 0.35
    assert ens.members == ["a", "b", "c"]
    assert ro.rollout_predictor(ens, None) is ens and ro.rollout_predictor(ens, 5) is ens
    plain = object()
    assert ro.rollout_predictor(plain, 1) is plain


def test_a_rule_episode_records_its_own_return_at_every_decision(sim, small_map):
    cfg = replace(ro.PROFILES["smoke"], epsilon=0.0)
    rec = ro.collect_episode(sim, start_of(small_map), 0, cfg)
    assert len(rec["phi"]) >= 3
    for x in ("_p", "_n"):
        T, n = rec["G" + x].shape
        rule = rec["rule" + x]
        assert (rec["taken" + x] == rule).all()
        # following the rule throughout, every decision's rule-slot return is the episode's reward
        np.testing.assert_allclose(rec["G" + x][np.arange(T), rule], rec["final_reward"])
        pad = rec["valid" + x] < 0.5
        assert np.isnan(rec["G" + x][pad]).all() and np.isfinite(rec["G" + x][~pad]).all()
    assert rec["map_p"].shape[1:] == (1, 128, 128) and rec["slots_p"].shape[2] == len(SLOT_FEATURES)


def test_collection_resumes_bit_for_bit_and_serves_both_variants(tmp_path):
    cfg = ro.PROFILES["smoke"]
    paths = ro.collect(tmp_path, cfg, progress=False)
    assert [p.name for p in paths] == ["episode_0000.npz", "episode_0001.npz"]
    kept = dict(np.load(paths[1]))
    paths[1].unlink()
    ro.collect(tmp_path, cfg, progress=False)  # redoes only the missing episode
    again = dict(np.load(paths[1]))
    for k, v in kept.items():
        if k not in ("wall_s", "cpu_s"):
            np.testing.assert_array_equal(again[k], v, err_msg=k)
    for variant in ro.VARIANTS:
        data = ro.load_dataset(tmp_path, variant)
        rows = np.arange(len(data["rule"]))
        assert (data["adv"][rows, data["rule"]] == 0).all()
        assert (data["adv"][data["valid"] < 0.5] == 0).all()
        assert set(data["episode"]) == {0, 1}
    # the No-Pred+ view carries no prediction score
    assert (ro.load_dataset(tmp_path, "no_pred_plus")["slots"][..., SLOT_FEATURES.index("prediction")] == 0).all()


def planted(n_states=64, n=6, seed=0):
    """States whose advantage is a known function of one slot feature (the path length)."""
    rng = np.random.default_rng(seed)
    slots = rng.uniform(-1, 1, (n_states, n, len(SLOT_FEATURES))).astype(np.float32)
    valid = np.ones((n_states, n), np.float32)
    valid[:, -1] = 0
    slots[:, -1] = 0
    rule = rng.integers(0, n - 1, n_states)
    value = 100 * slots[..., SLOT_FEATURES.index("path")]
    adv = np.where(valid > 0.5, value - value[np.arange(n_states), rule][:, None], 0.0)
    return {"map": rng.integers(0, 255, (n_states, 1, 128, 128)).astype(np.uint8),
            "slots": slots, "valid": valid, "budget": rng.uniform(0, 1, (n_states, 1)).astype(np.float32),
            "adv": adv.astype(np.float32), "rule": rule, "episode": np.arange(n_states) // 8}


def test_the_loss_ignores_the_states_own_value():
    data = planted(8)
    b = ro._take(data, np.arange(8))
    q = torch.randn(8, 6)
    shift = torch.randn(8, 1) * 50
    a, c = ro.advantage_loss(q, b, ro.RolloutConfig()), ro.advantage_loss(q + shift, b, ro.RolloutConfig())
    assert torch.allclose(a, c, atol=1e-5)
    # a huge bonus keeps the rule's slot; no bonus takes the argmax; padding is never chosen
    q[:, 5] = 1e9
    assert (ro.choose(q, b["valid"], b["rule"], 1e12) == b["rule"]).all()
    assert (ro.choose(q, b["valid"], b["rule"], 0.0) != 5).all()


def test_fit_learns_a_planted_advantage():
    data = planted()
    cfg = replace(ro.RolloutConfig(), **SMALL)
    before = ro.offline_gain(SlotQNet(channels=cfg.cnn_channels, map_features=cfg.map_features,
                                      hidden=cfg.hidden), data, 0.0)
    net = ro.fit(data, cfg, epochs=60)
    after = ro.offline_gain(net, data, 0.0)
    assert after["oracle"] > 20
    assert after["gain"] > 0.6 * after["oracle"] and after["gain"] > before["gain"] + 10
    assert ro.offline_gain(net, data, 1e6)["leaves_rule"] == 0.0


def test_held_out_split_is_by_whole_episodes():
    data = planted()
    data["files"] = np.asarray([f"e{i}" for i in range(8)])
    part, held = ro.split_episodes(data, 0.25, seed=0)
    assert len(part["rule"]) + len(held["rule"]) == 64
    assert not set(part["episode"]) & set(held["episode"]) and len(set(held["episode"])) == 2


@pytest.mark.parametrize("variant", ["mapexrl_plus", "no_pred_plus"])
def test_exported_policy_is_the_fitted_planner(tmp_path, sim, small_map, variant):
    cfg = replace(ro.RolloutConfig(), **SMALL)
    torch.manual_seed(3)
    net = SlotQNet(channels=cfg.cnn_channels, map_features=cfg.map_features, hidden=cfg.hidden).eval()
    for bonus in (0.0, 1e6):
        path = ro.export(net, variant, bonus, cfg, tmp_path / f"{bonus}" / "policy.pt", {})
        loaded, fitted = ro.RolloutPolicyPlanner.load(path), ro.RolloutPolicyPlanner(net, variant, bonus)
        assert loaded.bonus == bonus and loaded.variant == variant
        sim.reset(start_of(small_map))
        d, n = sim.decide(), 0
        while d is not None and n < 6:
            k = loaded.choose(d)
            assert k == fitted.choose(d)
            if bonus:
                assert k == best_utility_frontier(d)
            sim.drive(d, k)
            d, n = sim.decide(), n + 1
    # with a huge bonus it is the rule, through whole episodes of the planner interface
    assert run_episode(sim, ro.RolloutPolicyPlanner.load(path), start_of(small_map))["reward"] == \
        run_episode(sim, UtilityGreedy(), start_of(small_map))["reward"]
    # MapExRL+'s loader refuses the file (it would drop the rule bonus), and the reverse
    with pytest.raises(ValueError, match="not a MapExRL\\+ policy"):
        MapExRLPlusPlanner(path)
    with pytest.raises(FileNotFoundError, match="fit one with"):
        ro.RolloutPolicyPlanner.load(tmp_path / "nothing" / "policy.pt")
    torch.save({"format": "mapexrl_plus/1"}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="foreign.pt: not a rollout policy"):
        ro.RolloutPolicyPlanner.load(tmp_path / "foreign.pt")


def test_missing_or_foreign_data_is_a_clear_error(tmp_path, capsys):
    assert ro.main(["fit", "mapexrl_plus", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no collected episodes" in capsys.readouterr().err
    np.savez(tmp_path / "episode_0000.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="episode_0000.npz: not a rollout episode"):
        ro.load_dataset(tmp_path, "mapexrl_plus")
    with pytest.raises(ValueError, match="variant"):
        ro.load_dataset(tmp_path, "mapex")
    from mapexrl.artifacts import POLICY_ROOT
    with pytest.raises(ValueError, match="must not replace"):
        ro.fit_and_select("mapexrl_plus", tmp_path, POLICY_ROOT / "mapexrl_plus")
    with pytest.raises(ValueError, match="worker 2"):
        ro.collect(tmp_path, ro.PROFILES["smoke"], worker=2, workers=2)


def test_fit_and_select_writes_a_policy_chosen_on_validation(tmp_path):
    cfg = ro.PROFILES["smoke"]
    ro.collect(tmp_path / "data", cfg, progress=False)
    path = ro.fit_and_select("mapexrl_plus", tmp_path / "data", tmp_path / "pol", cfg, progress=False)
    import json
    run = json.loads((tmp_path / "pol" / "run.json").read_text())
    val = json.loads((tmp_path / "pol" / "validation.json").read_text())
    assert run["epochs"] in cfg.epochs and run["chosen"]["bonus"] in cfg.rule_bonuses
    assert {r["bonus"] for r in val["candidates"]} == set(cfg.rule_bonuses)
    assert max(r["minus_rule"] for r in val["candidates"]) == run["chosen"]["minus_rule"]
    assert ro.RolloutPolicyPlanner.load(path).bonus == run["chosen"]["bonus"]
    assert run["files"] == ["episode_0000.npz", "episode_0001.npz"]
    table = ro.summary([tmp_path / "pol"], tmp_path / "summary.md").read_text()
    assert table.count("| mapexrl_plus") == len(cfg.rule_bonuses) and table.count("(chosen)") == 1


def test_fit_command_takes_candidate_epochs_bonuses_and_starts(tmp_path, monkeypatch):
    seen = {}

    def fake(variant, data, out, cfg):
        seen.update(variant=variant, cfg=cfg)
        return Path(out) / "policy.pt"
    monkeypatch.setattr(ro, "fit_and_select", fake)
    assert ro.main(["fit", "no_pred_plus", "--data", str(tmp_path), "--out", str(tmp_path / "o"),
                    "--epochs", "20", "40", "--bonuses", "0.2", "0.4", "0.8",
                    "--validation-starts", "9"]) == 0
    cfg = seen["cfg"]
    assert seen["variant"] == "no_pred_plus"
    assert cfg.epochs == (20, 40) and cfg.rule_bonuses == (0.2, 0.4, 0.8)
    assert cfg.validation_starts == 9
    # without the flags the profile's own candidates stay
    assert ro.main(["fit", "no_pred_plus", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 0
    assert seen["cfg"] == ro.PROFILES["full"]
