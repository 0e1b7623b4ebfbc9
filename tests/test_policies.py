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

from stable_baselines3.common.callbacks import BaseCallback

from mapexrl.envs import FrontierExplorationEnv, MotionPrimitiveEnv
from mapexrl.maps import sample_starts
from mapexrl.planners import run_episode
from mapexrl.predictors import ObservedOnlyPredictor
from mapexrl.registry import missing_policy
from mapexrl.rl import agents, checkpoints, extractor, logs, training
from mapexrl.simulator import Simulator

REPO = Path(__file__).resolve().parents[1]


def tiny_sac(small_map, out, steps=60, seed=0, variant="mapexrl"):
    cfg = replace(training.PROFILES["sac"]["quick"], total_steps=steps, learning_starts=20,
                  checkpoint_every=20, seed=seed, threads=1)
    env = lambda: FrontierExplorationEnv(maps=[small_map], use_prediction=variant == "mapexrl")
    return training.train("sac", env, cfg, Path(out), variant, progress=False)


def test_extractor_shapes(small_map):
    env = FrontierExplorationEnv(maps=[small_map])
    ext = extractor.MapEncoderExtractor(env.observation_space, channels=(16, 32, 32), map_features=256)
    assert ext.features_dim == 256 + 51
    obs, _ = env.reset(seed=0)
    batch = {"map": torch.as_tensor(obs["map"][None], dtype=torch.float32) / 255.0,
             "frontiers": torch.as_tensor(obs["frontiers"][None])}
    assert ext(batch).shape == (1, 307)
    menv = MotionPrimitiveEnv(maps=[small_map])
    assert extractor.MapEncoderExtractor(menv.observation_space).features_dim == 257


def test_tiny_sac_trains_saves_and_loads(small_map, tmp_path):
    path = tiny_sac(small_map, tmp_path)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["num_timesteps"] == 60 and run["config"]["gamma"] == 0.99
    assert (tmp_path / "logs" / "progress.csv").exists()
    assert list((tmp_path / "logs").glob("events.out.tfevents*"))
    from stable_baselines3 import SAC
    # the committed file is the policy alone, far smaller than the full model
    assert path.name == "policy.pt" and path.stat().st_size < 0.7 * (tmp_path / "model.zip").stat().st_size
    full, b = SAC.load(tmp_path / "model.zip", device="cpu"), checkpoints.load_policy(path, "sac")
    # separate actor and critic encoders
    assert full.policy.actor.features_extractor is not full.policy.critic.features_extractor
    env = FrontierExplorationEnv(maps=[small_map])
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        x, _ = full.predict(obs, deterministic=True)
        y, _ = b.predict(obs, deterministic=True)
        assert np.array_equal(x, y)
        obs, _, term, _, _ = env.step(x)
        if term:
            break
    # the file holds the actor only; a full policy file (the older export) strips to the same
    saved = torch.load(path, weights_only=False)
    assert saved["parts"] == "actor" and all(k.startswith("actor.") for k in saved["state_dict"])
    old = tmp_path / "old_policy.pt"
    full.policy.save(str(old))
    size = old.stat().st_size
    assert checkpoints.load_policy(old, "sac").predict(obs, deterministic=True)[0].tolist() == \
        b.predict(obs, deterministic=True)[0].tolist()
    checkpoints.strip_to_actor(old)
    assert old.stat().st_size < 0.5 * size
    assert torch.load(old, weights_only=False)["state_dict"].keys() == saved["state_dict"].keys()
    c = checkpoints.load_policy(old, "sac")
    for name, v in b.actor.state_dict().items():
        assert torch.equal(v, c.actor.state_dict()[name])
    # as a planner in the simulator
    planner = agents.SACFrontierPlanner(path)
    sim = Simulator(small_map, ObservedOnlyPredictor())
    s = run_episode(sim, planner, sample_starts(small_map, 1, seed=2)[0])
    assert s["steps"] > 0 and s["decisions"] > 0


def test_same_seed_same_first_actions(small_map, tmp_path):
    from stable_baselines3 import SAC
    actions = []
    for run in ("a", "b"):
        cfg = replace(training.PROFILES["sac"]["quick"], learning_starts=10, batch_size=8, seed=5,
                      threads=1)
        env = FrontierExplorationEnv(maps=[small_map])
        model = SAC("MultiInputPolicy", env, learning_starts=cfg.learning_starts, batch_size=8,
                    buffer_size=300, seed=5, device="cpu",
                    policy_kwargs=dict(features_extractor_class=extractor.MapEncoderExtractor,
                                       share_features_extractor=False, net_arch=[32, 32]))
        seen = []

        class Record(BaseCallback):
            def _on_step(self):
                seen.append(np.array(self.locals["actions"]).copy())
                return True

        model.learn(total_timesteps=200, callback=Record())
        actions.append(np.concatenate(seen))
    # the first 200 actions, 190 of them after gradient updates began, bit for bit
    assert len(actions[0]) == 200 and np.array_equal(actions[0], actions[1])


def test_resume_after_kill_9(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "tests" / "policy_run.py"), str(out), "100"]
    proc = subprocess.Popen(cmd, cwd=REPO)
    t0 = time.time()
    while not (out / "checkpoint" / "step.json").exists():
        assert proc.poll() is None, "training ended before its first checkpoint"
        assert time.time() - t0 < 240
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "policy.pt").exists()
    at_kill = json.loads((out / "checkpoint" / "step.json").read_text())
    step = at_kill["num_timesteps"]
    assert 0 < step < 100 and (out / "checkpoint" / "replay_buffer.pkl").exists()
    episodes_before = (out / "monitor.monitor.csv").read_text()
    noted = {**json.loads((out / "run.json").read_text()), "paused_s": 1.5}
    (out / "run.json").write_text(json.dumps(noted))  # a note added between invocations
    subprocess.run(cmd, cwd=REPO, check=True)
    run = json.loads((out / "run.json").read_text())
    assert run["num_timesteps"] == 100 and (out / "policy.pt").exists()
    # training time summed over both invocations
    assert run["invocations"] == 2 and run["train_time_s"] > at_kill["wall_s"] > 0
    assert run["paused_s"] == 1.5 and "code_version_resumed" in run
    assert run["train_time_s"] > run["train_time_s_last_session"]
    # the resumed run appends to the episode log of the killed one (nothing lost)
    assert (out / "monitor.monitor.csv").read_text().startswith(episodes_before)
    log = logs.training_log(out)
    assert len(list((out / "logs").glob("events.out.tfevents.*"))) == 2
    assert log.step.max() > step and (log.tag == "rollout/ep_rew_mean").any()


def test_ppo_smoke(small_map, tmp_path):
    cfg = replace(training.PROFILES["ppo"]["quick"], total_steps=100, n_steps=50, batch_size=25,
                  threads=1)
    path = training.train("ppo", lambda: MotionPrimitiveEnv(maps=[small_map]), cfg, tmp_path,
                           "motion_primitive", progress=False)
    planner = agents.MotionPrimitivePolicy(path)
    sim = Simulator(small_map, ObservedOnlyPredictor())
    from mapexrl.config import Config, EpisodeConfig
    sim = Simulator(small_map, ObservedOnlyPredictor(), Config(episode=EpisodeConfig(budget_steps=30)))
    start = sample_starts(small_map, 1, seed=0)[0]
    s = run_episode(sim, planner, start, seed=3)
    assert s["steps"] == 30 and s["end_reason"] in ("budget", "iou", "no_frontier")
    # sampled moves, seeded per episode: the same seed replays the same episode
    traj = list(sim.log.trajectory)
    run_episode(sim, planner, start, seed=3)
    assert list(sim.log.trajectory) == traj


def test_missing_policy_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no trained policy"):
        agents.SACFrontierPlanner(tmp_path / "nope.pt")
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"truncated")
    with pytest.raises(ValueError, match=r"policy\.pt: not a trained PPO policy"):
        agents.MotionPrimitivePolicy(bad)


def test_export_is_resumed_from_the_full_model(small_map, tmp_path):
    """Killed between the full model and the policy export: a rerun exports, does not retrain."""
    path = tiny_sac(small_map, tmp_path, steps=30)
    # the export holds the actor only (the critics of a loaded policy are fresh initialisations)
    before = checkpoints.actor_state(checkpoints.load_policy(path, "sac"))
    path.unlink()
    mtime = (tmp_path / "model.zip").stat().st_mtime_ns
    assert tiny_sac(small_map, tmp_path, steps=30) == path
    assert (tmp_path / "model.zip").stat().st_mtime_ns == mtime  # not retrained
    after = checkpoints.actor_state(checkpoints.load_policy(path, "sac"))
    assert before.keys() == after.keys() and any(k.startswith("actor.") for k in before)
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_missing_policy_names_the_file(tmp_path):
    assert missing_policy("mapex", tmp_path) is None
    assert missing_policy("no_pred", tmp_path) == tmp_path / "no_pred" / "policy.pt"
    (tmp_path / "no_pred").mkdir()
    (tmp_path / "no_pred" / "policy.pt").write_bytes(b"x")
    assert missing_policy("no_pred", tmp_path) is None


def test_cli_train_quick_ppo(tmp_path, capsys):
    from mapexrl.cli import main
    assert main(["train", "motion_primitive", "--profile", "quick", "--threads", "1",
                 "--out", str(tmp_path / "mp")]) == 0
    assert (tmp_path / "mp" / "policy.pt").exists()
    info = json.loads((tmp_path / "mp" / "run.json").read_text())
    assert info["num_timesteps"] == 200 and info["config"]["threads"] == 1


def test_cli_evaluate_names_a_missing_policy(tmp_path, capsys):
    from mapexrl.cli import main
    assert main(["evaluate", "--methods", "mapexrl", "--policy-dir", str(tmp_path),
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "no trained policy" in err and str(tmp_path / "mapexrl" / "policy.pt") in err
    # other policies never write into the default folder of the committed episodes
    assert main(["evaluate", "--methods", "mapexrl", "--policy-dir", str(tmp_path)]) == 2
    assert "--policy-dir needs --out" in capsys.readouterr().err


def test_reward_scale_reaches_sac_not_the_episode_log(small_map, tmp_path):
    """reward_scale multiplies what SAC stores; the Monitor keeps the paper's reward."""
    from stable_baselines3.common.buffers import ReplayBuffer  # noqa: F401 (pickled type)
    import pickle
    import pandas as pd
    cfg = replace(training.PROFILES["sac"]["quick"], total_steps=60, learning_starts=20,
                  checkpoint_every=60, seed=0, threads=1, reward_scale=0.5)
    env = lambda: FrontierExplorationEnv(maps=[small_map])
    training.train("sac", env, cfg, tmp_path, "mapexrl", progress=False)
    mon = pd.read_csv(tmp_path / "monitor.monitor.csv", skiprows=1)
    buf = pickle.loads((tmp_path / "checkpoint" / "replay_buffer.pkl").read_bytes())
    n = int(mon.l.sum())
    assert len(mon) and mon.r.sum() > 0
    assert buf.rewards[:n].sum() == pytest.approx(0.5 * mon.r.sum(), rel=1e-4)


def test_generated_maps_join_the_training_maps():
    from mapexrl.envs.common import resolve_maps
    base = resolve_maps("train")
    cfg = replace(training.PROFILES["sac"]["paper"], generated_maps=2)
    maps = training.training_maps(cfg)
    assert len(maps) == len(base) + 2 and [m.map_id for m in maps[:len(base)]] == [m.map_id for m in base]
    assert training.training_maps(training.PROFILES["sac"]["paper"]) == "train"
    with pytest.raises(ValueError, match="at most 24"):
        training.training_maps(replace(cfg, generated_maps=99))


def test_cli_train_experiment_options_are_checked(capsys):
    from mapexrl.cli import main
    assert main(["train", "mapexrl", "--reward-scale", "0.001"]) == 2
    assert "needs --out" in capsys.readouterr().err
    assert main(["train", "motion_primitive", "--generated-maps", "4", "--out", "x"]) == 2
    assert "SAC options" in capsys.readouterr().err
