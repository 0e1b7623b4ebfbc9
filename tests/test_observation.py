"""The policy observation (mapexrl.observation): the map image against a slow reference, the
frontier vector against its definition, and the environment and the trained agents seeing the
same observation and taking the same steps."""
from pathlib import Path

import numpy as np
import pytest
import torch

from mapexrl import reference
from mapexrl.config import Config
from mapexrl.envs import FrontierExplorationEnv, MotionPrimitiveEnv
from mapexrl.maps import sample_starts
from mapexrl.observation import (decision_slots, frontier_vector, policy_observation,
                                 robot_image, slot_frontier)
from mapexrl.planners import NearestFrontier, run_episode
from mapexrl.predictors import ObservedOnlyPredictor, fixed_test_double
from mapexrl.rl import agents
from mapexrl.rl.checkpoints import export_policy
from mapexrl.rl.extractor import MapEncoderExtractor
from mapexrl.simulator import Simulator

CROP = 1600  # SPEC section 6: the robot-centred crop, cells


@pytest.mark.parametrize("shape,pose", [((40, 50), (20, 25)), ((40, 50), (0, 0)),
                                        ((40, 50), (39, 49)), ((1700, 90), (850, 3)),
                                        ((120, 2000), (5, 1999)), ((3, 3), (1, 1))])
def test_robot_image_matches_the_reference(rng, shape, pose):
    grid = rng.random(shape, dtype=np.float32)
    grid[rng.random(shape) < 0.3] = 0.5
    walls = rng.random(shape) < 0.02  # one-cell walls must survive the zoom
    grid[walls] = 1.0
    img = robot_image(grid, pose)
    assert img.shape == (1, 128, 128) and img.dtype == np.uint8
    assert np.array_equal(img, reference.robot_image(grid, pose, CROP))


def test_robot_image_keeps_a_one_cell_wall():
    grid = np.zeros((200, 200), np.float32)
    grid[:, 117] = 1.0  # a wall one cell thick, 17 cells right of the robot
    img = robot_image(grid, (100, 100))
    assert (img[0, :, :] == 255).any(axis=0).sum() == 1  # one column of the image is wall
    assert np.array_equal(img, reference.robot_image(grid, (100, 100), CROP))


def _decisions(m, n=4):
    sim = Simulator(m, fixed_test_double(m))
    seen = []
    run_episode(sim, NearestFrontier(), sample_starts(m, 1, seed=0)[0],
                on_decision=lambda s, d: seen.append(d) if len(seen) < n else None)
    return seen


def test_frontier_vector_follows_its_definition(small_map):
    cfg = Config()
    budget_m = cfg.episode.budget_steps * cfg.planning.cells_per_step * small_map.resolution_m
    for d in _decisions(small_map):
        for use_prediction in (True, False):
            vec = frontier_vector(d, cfg, use_prediction)
            slots = decision_slots(d, cfg, use_prediction)
            assert vec.shape == (5 * cfg.scoring.top_n + 1,) and vec.dtype == np.float32
            assert vec[-1] == pytest.approx(d.remaining_budget / cfg.episode.budget_steps)
            feats = vec[:-1].reshape(cfg.scoring.top_n, 5)
            for i, k in enumerate(slots.index):
                if k < 0:
                    assert not feats[i].any()  # padded slots are zeros
                    continue
                r, c = d.centres[k]
                expect = [(r - d.pose[0]) / 800, (c - d.pose[1]) / 800, d.utility[k],
                          d.prediction[k] if use_prediction else 0.0,
                          min(d.path_m[k] / budget_m, 1.0)]
                assert feats[i] == pytest.approx(np.float32(expect), abs=1e-6)
            obs, same = policy_observation(d, cfg, use_prediction)
            assert np.array_equal(obs["frontiers"], vec) and np.array_equal(same.index, slots.index)
            grid = d.mean if use_prediction else d.observed
            assert np.array_equal(obs["map"], reference.robot_image(grid, d.pose, CROP))


def test_slot_frontier_takes_the_best_valid_slot(small_map):
    d = _decisions(small_map, 1)[0]
    slots = decision_slots(d)
    action = np.linspace(1, -1, len(slots.index))
    action[0] = 5.0
    valid = np.flatnonzero(slots.valid)
    assert slot_frontier(action, slots) == slots.index[valid[0]]
    if len(valid) > 1:
        action[valid[0]] = -9.0
        assert slot_frontier(action, slots) == slots.index[valid[1]]


def _untrained(env, algo, path: Path) -> Path:
    from stable_baselines3 import PPO, SAC
    kwargs = dict(policy_kwargs=dict(features_extractor_class=MapEncoderExtractor,
                                     net_arch=[16, 16]), seed=0, device="cpu")
    model = (SAC("MultiInputPolicy", env, buffer_size=10, **kwargs) if algo == "sac"
             else PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, **kwargs))
    return export_policy(model, path)


@pytest.mark.parametrize("variant", ["mapexrl", "no_pred"])
def test_environment_and_agent_agree(small_map, tmp_path, variant):
    """A policy stepping the environment and the same policy as a planner in the evaluation loop
    drive the same episode: one observation, one action-to-frontier rule."""
    torch.set_num_threads(1)
    predictor = lambda m: fixed_test_double(m)
    env = FrontierExplorationEnv(maps=[small_map], predictor=predictor,
                                 use_prediction=variant == "mapexrl")
    cls = agents.SACFrontierPlanner if variant == "mapexrl" else agents.NoPredPlanner
    agent = cls(_untrained(env, "sac", tmp_path / "policy.pt"))
    start = tuple(int(x) for x in sample_starts(small_map, 1, seed=3)[0])
    obs, _ = env.reset(seed=0, options={"map": small_map, "start": start})
    done, n = False, 0
    while not done:
        d = env.decision
        mine, _ = policy_observation(d, agent.cfg, agent.use_prediction)
        assert all(np.array_equal(obs[k], mine[k]) for k in obs)
        action, _ = agent.model.predict(obs, deterministic=True)
        assert slot_frontier(action, env.slots) == agent.choose(d)
        obs, _, done, _, info = env.step(action)
        n += 1
    sim = Simulator(small_map, predictor(small_map))
    summary = run_episode(sim, agent, start)
    assert n >= 2 and summary["decisions"] == info["episode_summary"]["decisions"]
    assert summary["reward"] == info["episode_summary"]["reward"]
    assert np.array_equal(sim.log.trajectory, env.sim.log.trajectory)


def test_motion_environment_and_agent_agree(small_map, tmp_path):
    torch.set_num_threads(1)
    cfg = Config()
    env = MotionPrimitiveEnv(maps=[small_map], cfg=cfg)
    agent = agents.MotionPrimitivePolicy(_untrained(env, "ppo", tmp_path / "policy.pt"))
    start = tuple(int(x) for x in sample_starts(small_map, 1, seed=1)[0])
    obs, _ = env.reset(seed=0, options={"map": small_map, "start": start})
    torch.manual_seed(7)  # what the agent's run_episode seeds with seed=7
    done = False
    while not done:
        action, _ = agent.model.predict(obs, deterministic=False)
        obs, _, done, _, info = env.step(action)
    sim = Simulator(small_map, ObservedOnlyPredictor(), cfg)  # the environment's default
    summary = agent.run_episode(sim, start, seed=7)
    assert summary["steps"] == info["episode_summary"]["steps"] > 10
    assert np.array_equal(sim.log.trajectory, env.sim.log.trajectory)
