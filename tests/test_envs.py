import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from mapexrl.envs import FRONTIER_ENV_ID, MOTION_ENV_ID, FrontierExplorationEnv, MotionPrimitiveEnv
from mapexrl.envs.motion import COLLISION_PENALTY, MOVES
from mapexrl.maps import sample_starts
from mapexrl.predictors import fixed_test_double


def frontier_env(small_map, **kw):
    return FrontierExplorationEnv(maps=[small_map], predictor=fixed_test_double, **kw)


def test_registered_ids(small_map):
    env = gym.make(FRONTIER_ENV_ID, maps=[small_map])
    assert isinstance(env.unwrapped, FrontierExplorationEnv)
    env = gym.make(MOTION_ENV_ID, maps=[small_map])
    assert isinstance(env.unwrapped, MotionPrimitiveEnv)


@pytest.mark.parametrize("use_prediction", [True, False])
def test_frontier_env_passes_checkers(small_map, use_prediction):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(frontier_env(small_map, use_prediction=use_prediction), skip_render_check=True)
        sb3_check_env(frontier_env(small_map, use_prediction=use_prediction))


def test_motion_env_passes_checkers(small_map):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(MotionPrimitiveEnv(maps=[small_map]), skip_render_check=True)
        sb3_check_env(MotionPrimitiveEnv(maps=[small_map]))


def rollout(env, seed, n_steps=400):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [obs]
    total = 0.0
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        trace.append(obs)
        total += r
        if term or trunc:
            break
    return trace, total, info


@pytest.mark.parametrize("make", ["frontier", "motion"])
def test_two_env_determinism(small_map, make):
    ctor = (lambda: frontier_env(small_map)) if make == "frontier" else \
        (lambda: MotionPrimitiveEnv(maps=[small_map]))
    (t1, r1, i1), (t2, r2, i2) = rollout(ctor(), 3), rollout(ctor(), 3)
    assert len(t1) == len(t2) and r1 == r2
    for a, b in zip(t1, t2):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    t3, _, _ = rollout(ctor(), 4)
    assert len(t3) != len(t1) or any(not np.array_equal(a["map"], b["map"]) for a, b in zip(t1, t3))


def test_frontier_episode_reward_and_info(small_map):
    env = frontier_env(small_map)
    trace, total, info = rollout(env, 0)
    s = info["episode_summary"]
    assert total == pytest.approx(s["reward"])  # the only reward is the final one
    assert s["reward"] == pytest.approx(max(0, s["final_iou"] - 0.4) * 1000 + s["remaining_budget"])
    obs = trace[1]
    v = obs["frontiers"]
    assert v.shape == (51,) and -1 <= v.min() and v.max() <= 1
    assert obs["map"].shape == (1, 128, 128) and obs["map"].dtype == np.uint8


def test_reset_options_and_action_mask(small_map):
    env = frontier_env(small_map)
    start = tuple(int(x) for x in sample_starts(small_map, 1, seed=9)[0])
    obs, info = env.reset(seed=0, options={"map": small_map, "start": start})
    assert info["pose"] == start and info["map"] == small_map.map_id
    mask = info["action_mask"]
    # an action preferring an invalid slot still drives to a valid one
    if not mask.all():
        a = np.where(mask, -1.0, 1.0).astype(np.float32)
        env.step(a)
        assert env.sim.log.goals  # a goal was chosen among the valid slots


def test_render_rgb_array(small_map):
    env = frontier_env(small_map, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and img.std() > 0
    menv = MotionPrimitiveEnv(maps=[small_map], render_mode="rgb_array")
    menv.reset(seed=0)
    assert menv.render().shape[2] == 3


def test_motion_collision_penalty(small_map):
    env = MotionPrimitiveEnv(maps=[small_map])
    env.reset(seed=0)
    # drive north until a wall stops the robot: that move is penalised
    for _ in range(100):
        obs, r, term, trunc, info = env.step(0)
        if info["collided"]:
            assert r <= -COLLISION_PENALTY + 1.0
            break
    else:
        pytest.fail("never collided")
    assert len(MOVES) == 8


def test_motion_env_does_not_end_when_the_robot_hugs_a_wall():
    """A compass-stepping robot inside the planner's wall inflation sees no *reachable* frontier;
    that must not end the episode (it did, and PPO learned to end episodes that way)."""
    from .conftest import corridor_map
    m, start = corridor_map()
    env = MotionPrimitiveEnv(maps=[m], predictor="observed")
    env.reset(seed=0, options={"start": start})
    south = int(np.flatnonzero((MOVES[:, 0] > 0) & (MOVES[:, 1] == 0))[0])
    west = int(np.flatnonzero((MOVES[:, 0] == 0) & (MOVES[:, 1] < 0))[0])
    for a in [south] * 2 + [west] * 28:  # into the corridor's bottom-left corner, and stay
        _, _, term, _, _ = env.step(a)
        assert not term, env.sim.end_reason
    assert env.sim.pose == (m.shape[0] - 2, 1)  # in the corner, inside the wall inflation


def test_env_accepts_a_predictor_name(small_map):
    env = FrontierExplorationEnv(maps=[small_map], predictor="observed")
    obs, _ = env.reset(seed=1)
    assert obs["map"].shape == (1, 128, 128)
