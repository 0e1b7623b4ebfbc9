"""Simulator figures on the largest test map (50015848, or a generated plan of its size):
one full Nearest-Frontier episode (B = 500), one MapEx episode with the test-double predictor
(only our own code timed), and decisions per second of the frontier environment with the
observed-only predictor."""
from __future__ import annotations

import time

import numpy as np

from mapexrl import maps
from mapexrl.envs import FrontierExplorationEnv
from mapexrl.planners import MapExPlanner, NearestFrontier, run_episode
from mapexrl.predictors import ObservedOnlyPredictor, fixed_test_double
from mapexrl.simulator import Simulator

from .core import fig, largest_map


def run(quick: bool = False) -> dict:
    m, _ = largest_map()
    starts = maps.sample_starts(m, 4 if quick else 8, seed=1)
    out = {}
    for name, planner, predictor, target in (
            ("nearest", NearestFrontier(), ObservedOnlyPredictor(), "<= 1.5 s"),
            ("mapex_test_double", MapExPlanner(), fixed_test_double(m), "<= 3 s")):
        sim = Simulator(m, predictor)
        run_episode(sim, planner, starts[0])  # warm-up (JIT)
        times, decisions = [], []
        for s in starts:
            t = time.perf_counter()
            summary = run_episode(sim, planner, s)
            times.append(time.perf_counter() - t)
            decisions.append(summary["decisions"])
        out[f"episode_{name}_s"] = fig(np.mean(times), "s", target)
        out[f"episode_{name}_max_s"] = fig(np.max(times), "s")
        out[f"episode_{name}_decisions"] = fig(np.mean(decisions), "decisions")
    env = FrontierExplorationEnv(maps=[m])
    env.reset(seed=0)
    env.step(env.action_space.sample())
    n, t = 0, time.perf_counter()
    for ep in range(2 if quick else 4):
        env.reset(seed=ep)
        env.action_space.seed(ep)
        done = False
        while not done:
            _, _, done, _, _ = env.step(env.action_space.sample())
            n += 1
    out["frontier_env_decisions_per_s"] = fig(n / (time.perf_counter() - t), "decisions/s")
    return out
