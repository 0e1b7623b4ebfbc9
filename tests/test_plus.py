"""MapExRL+ / No-Pred+ (issue 15): slots, dense reward, slot-structured networks, replay buffer,
pretraining, validation maps, resumption, the exported planner."""
import json
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from mapexrl import artifacts
from mapexrl.maps import sample_starts, split_ids
from mapexrl.planners import UtilityGreedy, run_episode
from mapexrl.predictors import fixed_test_double
from mapexrl.registry import make_planner
from mapexrl.rl import plus
from mapexrl.rl.plus_nets import SlotActor, SlotCritic, SlotQNet, as_batch, chosen_slot
from mapexrl.planners import best_utility_frontier
from mapexrl.rl.slots import (DISTANCE_CLIP, SLOT_FEATURES, SLOTS, plus_observation,
                              potential, union_slots)
from mapexrl.simulator import Simulator
from mapexrl.sources import GENERATED_SEEDS
from tests.conftest import informative_double

REPO = Path(__file__).resolve().parents[1]
SMALL_NET = dict(map_features=16, hidden=(32, 32))


def tiny_cfg(**kw):
    cfg = replace(plus.PROFILES["smoke"], total_decisions=36, seed_decisions=12, pretrain_steps=8,
                  batch_size=8, validate_every=18, generated_maps=1, validation_maps=1,
                  threads=1, hidden=(32, 32), map_features=16)
    return replace(cfg, **kw)


def decisions(small_map, starts=3, choose=None):
    """Every decision of a few rule episodes on the small map (with a variance field)."""
    sim = Simulator(small_map, fixed_test_double(small_map))
    out = []
    for start in sample_starts(small_map, starts, seed=4):
        sim.reset(start)
        d = sim.decide()
        while d is not None:
            out.append(d)
            k = best_utility_frontier(d) if choose is None else choose(d)
            sim.drive(d, k)
            d = sim.decide()
    return out


# --- slots and observation -------------------------------------------------------------------
def test_union_slots_hold_the_best_utility_frontier(small_map):
    rng = np.random.default_rng(0)

    def random_choice(d):
        return int(rng.choice(np.flatnonzero(d.candidate)))

    ds = decisions(small_map, choose=random_choice)
    assert len(ds) > 10
    rule = UtilityGreedy()
    for d in ds:
        for variant, cfg in SLOTS.items():
            s = union_slots(d, slots=cfg)
            idx = s.index[s.valid]
            assert rule.choose(d) in idx  # the rule's frontier is always on offer
            assert len(set(idx)) == len(idx) and (s.index[len(idx):] == -1).all()
            assert d.candidate[idx].all()
        s = union_slots(d, slots=SLOTS["mapexrl_plus"])
        top_pred = d.top_n.index[d.top_n.valid][:5]
        assert set(top_pred) <= set(s.index) and s.from_prediction[np.isin(s.index, top_pred)].all()
        # No-Pred+ never reads the prediction score
        obs, _ = plus_observation(d, use_prediction=False)
        assert (obs["slots"][:, SLOT_FEATURES.index("prediction")] == 0).all()


def test_observation_is_unit_scale_with_validity_flags(small_map):
    for d in decisions(small_map, starts=1):
        obs, s = plus_observation(d)
        assert obs["map"].dtype == np.uint8 and obs["map"].shape == (1, 128, 128)
        assert np.array_equal(obs["valid"], s.valid.astype(np.float32))
        assert (obs["slots"][~s.valid] == 0).all()
        assert np.abs(obs["slots"]).max() <= DISTANCE_CLIP
        assert 0 < obs["budget"][0] <= 1


# --- dense reward ----------------------------------------------------------------------------
@pytest.mark.parametrize("scale", [1.0, 0.01])
def test_shaped_return_is_paper_return_minus_initial_potential(small_map, scale):
    sim = Simulator(small_map, fixed_test_double(small_map))
    cfg = replace(plus.PlusConfig(), reward_scale=scale)
    rng = np.random.default_rng(1)
    for start in sample_starts(small_map, 3, seed=9):
        sim.reset(start)
        first = sim.decide()
        phi0 = potential(first.iou, first.remaining_budget)
        sim.reset(start)  # run_plus_episode resets again: the same first decision

        def choose(obs, slots, decision):
            return int(rng.choice(np.flatnonzero(slots.valid))), -1

        ep = plus.run_plus_episode(sim, start, choose, True, cfg)
        paper = ep["summary"]["reward"]
        assert paper > 0 and len(ep["rewards"]) == ep["summary"]["decisions"]
        assert float(np.sum(ep["rewards"], dtype=np.float64)) == pytest.approx(
            scale * (paper - phi0), abs=1e-3 * max(scale, 0.01))


# --- networks --------------------------------------------------------------------------------
def _obs_batch(small_map, n=4):
    return as_batch([plus_observation(d)[0] for d in decisions(small_map, starts=1)[:n]])


def _permute(b, perm):
    return {**b, "slots": b["slots"][:, perm], "valid": b["valid"][:, perm]}


def test_slot_head_is_permutation_equivariant(small_map):
    torch.manual_seed(0)
    b = _obs_batch(small_map)
    perm = torch.as_tensor(np.random.default_rng(3).permutation(10))
    for net in (SlotActor(**SMALL_NET), SlotCritic(**SMALL_NET), SlotQNet(**SMALL_NET)):
        with torch.no_grad():
            out, out_p = net(b), net(_permute(b, perm))
        for x, y in zip(out if isinstance(out, tuple) else (out,),
                        out_p if isinstance(out_p, tuple) else (out_p,)):
            assert torch.allclose(x[:, perm], y, atol=1e-6)
            assert not torch.allclose(x, y)  # the slots do differ


def test_critic_q_depends_on_the_chosen_slot_only(small_map):
    torch.manual_seed(0)
    b = _obs_batch(small_map)
    critic = SlotCritic(**SMALL_NET)
    g = torch.Generator().manual_seed(1)
    a = torch.rand((len(b["valid"]), 10), generator=g) * 2 - 1
    k = chosen_slot(a, b["valid"])
    assert (b["valid"].gather(1, k.view(-1, 1)) == 1).all()  # never a padded slot
    with torch.no_grad():
        q = critic.hard_q(b, a)
        values = critic(b)
        assert torch.equal(q, values.gather(1, k.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1))
        for _ in range(5):  # redraw every other dimension below the chosen one
            top = a.gather(1, k.view(-1, 1))
            other = -1 + (top + 1) * torch.rand(a.shape, generator=g) * 0.999
            a2 = torch.where(torch.arange(10).view(1, -1) == k.view(-1, 1), a, other)
            assert torch.equal(chosen_slot(a2, b["valid"]), k)
            assert torch.equal(critic.hard_q(b, a2), q)
        # another chosen slot: that slot's value
        a3 = a.clone()
        j = (k + 1) % b["valid"].sum(-1).long()
        a3.scatter_(1, j.view(-1, 1), 2.0)
        assert torch.equal(critic.hard_q(b, a3), values.gather(1, j.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1))
    # the soft relaxation is differentiable in the action and tends to the hard value
    a.requires_grad_(True)
    critic.soft_q(b, a, 0.1).sum().backward()
    assert a.grad.abs().sum() > 0
    with torch.no_grad():
        assert torch.allclose(critic.soft_q(b, a * 1e4, 1.0), q, atol=1e-4)


def test_padded_slots_carry_no_entropy(small_map):
    b = _obs_batch(small_map, n=1)
    actor = SlotActor(**SMALL_NET)
    _, logp = actor.sample(b, torch.Generator().manual_seed(0))
    b2 = {**b, "valid": torch.zeros_like(b["valid"])}
    _, logp0 = actor.sample(b2, torch.Generator().manual_seed(0))
    assert torch.isfinite(logp).all() and float(logp0.detach()) == 0.0


# --- replay buffer ---------------------------------------------------------------------------
def _fake_episode(n_slots, T, tag):
    e = plus.empty_observation(n_slots)
    obs = [{k: v.copy() if v.dtype == np.uint8 else np.full_like(v, tag * 100 + t)
            for k, v in e.items()} for t in range(T)]
    return obs, list(range(T)), [0] * T, np.full(T, float(tag), np.float32)


def test_replay_buffer_drops_whole_old_episodes_consistently():
    buf = plus.ReplayBuffer(capacity=10, n_slots=3)
    for tag, T in enumerate([4, 3, 5, 2, 6], start=1):
        buf.add_episode(*_fake_episode(3, T, tag), gamma=1.0, seeded=False)
        assert buf.size <= 10 and buf.n_obs == buf.size + 1
    kept = buf.reward[:buf.size]
    assert set(kept) == {4.0, 5.0} and buf.size == 8  # episodes 4 (2) and 5 (6)
    for i in range(buf.size):
        tag, t = int(buf.reward[i]), int(buf.action[i])
        assert buf.obs["budget"][buf.obs_idx[i], 0] == tag * 100 + t
        nxt = buf.next_idx[i]
        assert (nxt == 0) == bool(buf.done[i])
        if nxt:
            assert buf.obs["budget"][nxt, 0] == tag * 100 + t + 1
        T = int((buf.reward[:buf.size] == tag).sum())
        assert buf.mc_return[i] == pytest.approx(tag * (T - t))
    copy = plus.ReplayBuffer(capacity=10, n_slots=3)
    copy.load(buf.state())
    assert all(np.array_equal(getattr(copy, k)[:8], getattr(buf, k)[:8]) for k in copy.TRANSITION)


# --- pretraining -----------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ["sac", "dqn"])
def test_pretraining_clones_the_rule(small_map, algorithm):
    torch.manual_seed(0)
    torch.set_num_threads(1)
    cfg = tiny_cfg(algorithm=algorithm)
    learner = plus.LEARNERS[algorithm](cfg)
    buf = plus.ReplayBuffer(200, 10)
    # the prediction score must rank something: the plain double's mean is 0, so its p(1 - p) is 0
    sim = Simulator(small_map, informative_double(small_map))
    rng = np.random.default_rng(0)

    def choose(obs, slots, decision):
        rule = plus.rule_slot(slots, decision)
        return (int(rng.choice(np.flatnonzero(slots.valid))) if rng.random() < 0.3 else rule), rule

    for start in sample_starts(small_map, 2, seed=5):
        ep = plus.run_plus_episode(sim, start, choose, True, cfg)
        buf.add_episode(ep["obs"], ep["actions"], ep["rule_slots"], ep["rewards"], 1.0, True)
    state = plus.RunState()

    def agreement():
        b = buf.batch(np.arange(buf.size))
        with torch.no_grad():
            pick = chosen_slot(learner.policy_scores(b["obs"]), b["obs"]["valid"])
        return float((pick == b["rule_slot"]).float().mean())

    before = agreement()
    losses = []
    for _ in range(150):
        losses.append(learner.pretrain_step(plus._sample(buf, replace(cfg, batch_size=16), state)))
        state.grad_steps += 1
    assert agreement() >= 0.9 > before
    # the critic regresses the Monte-Carlo returns (order 1 at reward scale 0.01)
    first, last = (np.mean([x["critic_loss"] for x in part]) for part in (losses[:10], losses[-10:]))
    assert last < (0.6 if algorithm == "sac" else 0.9) * first  # DQN: Huber + margin


# --- validation maps -------------------------------------------------------------------------
def test_validation_never_touches_test_maps():
    cfg = plus.PlusConfig()
    val, starts = plus.validation_maps(replace(cfg, validation_maps=2, validation_size_m=(13.0, 40.0)))
    ids = {m.map_id for m in val}
    forbidden = set(split_ids("test")) | {f"gen_{s:05d}" for s in GENERATED_SEEDS["test"]} | {
        f"gen_{s:05d}" for s in plus.GENERATED_EVAL_SEEDS}
    assert ids and not ids & forbidden and set(starts) == ids
    train_ids = {f"gen_{s:05d}" for s in plus.TRAIN_GENERATED_SEEDS} | set(split_ids("train"))
    assert not ids & train_ids
    assert not set(plus.VALIDATION_SEEDS) & set(plus.TRAIN_GENERATED_SEEDS)
    from mapexrl.sources import generated_maps
    with pytest.raises(ValueError, match="validation may not use test"):
        plus.check_not_test(generated_maps("test")[:1])


# --- training: end to end, resumption, the planner -------------------------------------------
def _weights(path):
    return torch.load(path, weights_only=False)["weights"]


@pytest.mark.parametrize("algorithm", ["sac", "dqn"])
def test_interrupted_run_resumes_to_the_same_result(tmp_path, algorithm):
    cfg = tiny_cfg(algorithm=algorithm)
    a = plus.train_plus("mapexrl_plus", tmp_path / "a", cfg, progress=False)
    b_dir = tmp_path / "b"
    plus.train_plus("mapexrl_plus", b_dir, cfg, progress=False, stop_after_episodes=3)
    assert not (b_dir / "policy.pt").exists()
    b = plus.train_plus("mapexrl_plus", b_dir, cfg, progress=False)
    wa, wb = _weights(a), _weights(b)
    for net in wa:
        assert all(torch.equal(wa[net][k], wb[net][k]) for k in wa[net])
    run_a, run_b = (json.loads((d / "run.json").read_text()) for d in (tmp_path / "a", b_dir))
    assert run_b["invocations"] == 2 and run_a["validations"] == run_b["validations"]
    assert run_a["decisions"] >= 36 and len(run_a["validations"]) >= 1
    v = run_a["validations"][0]
    for key in ("critic_actor_agreement", "q_utility_spearman", "q_sensitivity_hard",
                "q_sensitivity_soft", "rule_agreement", "minus_rule", "minus_rule_ci95"):
        assert key in v
    assert v["q_sensitivity_hard"] == 0.0
    log = [json.loads(x) for x in (tmp_path / "a" / "train_log.jsonl").read_text().splitlines()]
    # the resumed run's log is the uninterrupted one's, row for row (nothing lost or doubled)
    assert (b_dir / "train_log.jsonl").read_text() == (tmp_path / "a" / "train_log.jsonl").read_text()
    assert {r["phase"] for r in log if r["event"] == "episode"} == {"seed", "finetune"}
    assert any(r["event"] == "pretrained" for r in log)
    # the run's summary: the validation table and the training curves
    from mapexrl.rl import plus_summary
    assert plus_summary.run_table(tmp_path / "a").count("\n| ") == 1 + len(run_a["validations"])
    png = plus_summary.training_figure([tmp_path / "a", b_dir], tmp_path / "curves.png")
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 10_000


def test_resume_after_kill_9_matches_an_uninterrupted_run(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(
        "import sys\nfrom dataclasses import replace\nsys.path.insert(0, %r)\n"
        "from tests.test_plus import tiny_cfg\nfrom mapexrl.rl import plus\n"
        "plus.train_plus('no_pred_plus', sys.argv[1], tiny_cfg(total_decisions=48), progress=False)\n"
        % str(REPO))
    ref = tmp_path / "ref"
    subprocess.run([sys.executable, str(script), str(ref)], cwd=REPO, check=True)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, str(script), str(out)], cwd=REPO)
    state = out / "checkpoint" / "state.pt"
    while not state.exists():
        assert proc.poll() is None, "the run ended before its first checkpoint"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "policy.pt").exists()
    subprocess.run([sys.executable, str(script), str(out)], cwd=REPO, check=True)
    wa, wb = _weights(ref / "policy.pt"), _weights(out / "policy.pt")
    assert (out / "train_log.jsonl").read_text() == (ref / "train_log.jsonl").read_text()
    assert all(torch.equal(wa["actor"][k], wb["actor"][k]) for k in wa["actor"])
    assert json.loads((out / "run.json").read_text())["invocations"] >= 2


def test_exported_policy_is_a_planner(tmp_path, small_map):
    cfg = tiny_cfg(total_decisions=20, validate_every=1000)
    path = plus.train_plus("no_pred_plus", tmp_path / "no_pred_plus", cfg, progress=False)
    assert path.stat().st_size < 3e6
    planner = make_planner("no_pred_plus", policy_dir=tmp_path)
    assert_replays_alike(Simulator(small_map, fixed_test_double(small_map)), planner,
                         sample_starts(small_map, 1, seed=2)[0])
    # a finished run returns at once
    mtime = path.stat().st_mtime_ns
    assert plus.train_plus("no_pred_plus", tmp_path / "no_pred_plus", cfg, progress=False) == path
    assert path.stat().st_mtime_ns == mtime
    with pytest.raises(ValueError, match="another configuration"):
        (tmp_path / "no_pred_plus" / "run.json").unlink()
        plus.train_plus("no_pred_plus", tmp_path / "no_pred_plus", replace(cfg, gamma=0.9),
                        progress=False)


def assert_replays_alike(sim, planner, start) -> dict:
    """Two episodes of ``planner`` from ``start`` on ``sim``: at least one decision, the same
    reward and trajectory (a deterministic planner); returns the first summary."""
    s1 = run_episode(sim, planner, start)
    traj = list(sim.log.trajectory)
    s2 = run_episode(sim, planner, start)
    assert s1["decisions"] > 0 and s1["reward"] == s2["reward"] and list(sim.log.trajectory) == traj
    return s1


def test_bad_policy_file_is_a_clear_error(tmp_path):
    from mapexrl.rl.plus_agents import MapExRLPlusPlanner
    with pytest.raises(FileNotFoundError, match="no trained policy"):
        MapExRLPlusPlanner(tmp_path / "nope.pt")
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"truncated")
    with pytest.raises(ValueError, match="not a MapExRL\\+ policy"):
        MapExRLPlusPlanner(bad)


def test_wall_clock_cap_stops_and_a_larger_cap_goes_on(tmp_path):
    cfg = tiny_cfg(total_decisions=24, validate_every=1000, max_hours=1e-9)
    path = plus.train_plus("no_pred_plus", tmp_path, cfg, progress=False)
    run = json.loads((tmp_path / "run.json").read_text())
    assert path.exists() and run["capped"] and not run["complete"] and run["decisions"] == 0
    plus.train_plus("no_pred_plus", tmp_path, replace(cfg, max_hours=None), progress=False)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["complete"] and not run["capped"] and run["decisions"] >= 24
    assert run["invocations"] == 2


def test_finetune_bc_weight_reaches_the_actor_only():
    """bc_weight_finetune anchors the actor to the rule's slot on seeded transitions; the
    critic's update is the same with or without it."""
    buf = plus.ReplayBuffer(64, 10)
    obs, acts, rules, rew = _fake_episode(10, 32, 1)
    for o in obs:
        o["valid"][:6] = 1
    buf.add_episode(obs, [t % 6 for t in acts], [2] * 32, rew * 0.01, 1.0, True)
    after = {}
    for w in (0.0, 1.0):
        torch.manual_seed(0)
        learner = plus.SACLearner(tiny_cfg(bc_weight_finetune=w))
        batch = plus._sample(buf, tiny_cfg(), plus.RunState())
        learner.update(batch, torch.Generator().manual_seed(0))
        after[w] = (learner.actor.state_dict(), learner.critic.state_dict())
    assert all(torch.equal(after[0.0][1][k], after[1.0][1][k]) for k in after[0.0][1])
    assert not all(torch.equal(after[0.0][0][k], after[1.0][0][k]) for k in after[0.0][0])


def test_cli_train_runs_the_successors(tmp_path, monkeypatch, capsys):
    """`python -m mapexrl train mapexrl_plus` reaches train_plus with the profile's config."""
    from mapexrl import cli
    from mapexrl.rl import plus
    seen = {}

    def fake(variant, out, cfg, data_dir=None):
        seen.update(variant=variant, out=out, cfg=cfg, data_dir=data_dir)
        return tmp_path / "policy.pt"
    monkeypatch.setattr(plus, "train_plus", fake)
    assert cli.main(["train", "no_pred_plus", "--profile", "quick", "--out", str(tmp_path),
                     "--seed", "3", "--threads", "1"]) == 0
    assert seen["variant"] == "no_pred_plus" and seen["out"] == str(tmp_path)
    assert seen["cfg"] == replace(plus.PROFILES["smoke"], seed=3, threads=1)
    assert cli.main(["train", "mapexrl_plus"]) == 0 and seen["cfg"] == replace(plus.PROFILES["full"], seed=0)
    assert seen["out"] is None  # train_plus's default: weights/policies/mapexrl_plus
    # the lookahead forms: the base variant, the lookahead profiles, their own folder
    assert cli.main(["train", "mapexrl_plus_lookahead"]) == 0
    assert seen["variant"] == "mapexrl_plus" and seen["cfg"] == replace(plus.PROFILES["lookahead"], seed=0)
    assert seen["out"] == artifacts.policy_path("mapexrl_plus_lookahead").parent
    assert cli.main(["train", "no_pred_plus_lookahead", "--profile", "quick", "--out", str(tmp_path)]) == 0
    assert seen["variant"] == "no_pred_plus" and seen["out"] == str(tmp_path)
    assert seen["cfg"] == replace(plus.PROFILES["smoke_lookahead"], seed=0)
    assert cli.main(["train", "no_pred_plus_lookahead", "--profile", "quick"]) == 2
    assert "--profile quick needs --out" in capsys.readouterr().err
    assert cli.main(["train", "mapexrl_plus", "--reward-scale", "2"]) == 2
    assert "options of the paper's SAC" in capsys.readouterr().err


def test_paired_gap_of_two_validations():
    rows = [{"map": "a", "start": [1, 2], "reward": 10.0}, {"map": "b", "start": [3, 4], "reward": 4.0},
            {"map": "a", "start": [5, 6], "reward": 7.0}]
    rule = [{"map": "a", "start": [5, 6], "reward": 5.0}, {"map": "a", "start": [1, 2], "reward": 6.0},
            {"map": "b", "start": [3, 4], "reward": 4.0}]
    mean, half = plus.paired_gap(rows, rule)       # differences 4, 0, 2 (paired by start)
    assert mean == pytest.approx(2.0)
    assert half == pytest.approx(4.303 * 2.0 / 3 ** 0.5, rel=1e-3)  # t(0.975, 2) x sd / sqrt(n)
    with pytest.raises(ValueError, match="different starts"):
        plus.paired_gap(rows[:2], rule)
