"""Trained policies behind the :class:`~mapexrl.planners.Planner` interface, so that the
evaluation runner treats them like every other method (:mod:`mapexrl.registry` names them).

They read the observation of :func:`mapexrl.observation.policy_observation` (frontier policies)
or :func:`mapexrl.observation.motion_observation` and step like the environments of
:mod:`mapexrl.envs`, through the same functions.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..artifacts import policy_path
from ..config import Config
from ..motion import apply_move
from ..observation import motion_observation, policy_observation, slot_frontier
from ..planners import Planner
from .checkpoints import load_policy
from .plus_agents import MapExRLPlusPlanner, NoPredPlusPlanner  # noqa: F401 (registry names)
from .plus_lookahead import MapExRLPlusLookaheadPlanner, NoPredPlusLookaheadPlanner  # noqa: F401


class SACFrontierPlanner(Planner):
    """A trained SAC policy choosing among the top-N frontier slots (deterministic actions).

    Args:
        path: the exported policy (default: the committed ``weights/policies/mapexrl/policy.pt``).
        cfg: the configuration the observation is built with; None (default) = the simulator's,
            as the environment does.
    """

    name = "mapexrl"
    uses_prediction = True
    use_prediction = True

    def __init__(self, path: str | Path | None = None, cfg: Config | None = None):
        self.model = load_policy(path or policy_path(self.name), "sac")
        self.cfg = cfg

    def choose(self, decision) -> int:
        obs, slots = policy_observation(decision, self.cfg, self.use_prediction)
        action, _ = self.model.predict(obs, deterministic=True)
        return slot_frontier(action, slots)


class NoPredPlanner(SACFrontierPlanner):
    """The No-Pred ablation: the observed map in the image, slots by utility score."""

    name = "no_pred"
    uses_prediction = False
    use_prediction = False


class MotionPrimitivePolicy(Planner):
    """The PPO motion-primitive policy; runs its own step loop (no frontier decisions)."""

    name = "motion_primitive"

    def __init__(self, path: str | Path | None = None, deterministic: bool = False):
        #: sample the moves (seeded per episode) rather than take the most likely one: the
        #: argmax policy walks into a wall and stays there (docs/deviations.md)
        self.deterministic = deterministic
        self.model = load_policy(path or policy_path(self.name), "ppo")

    def choose(self, decision) -> int:  # pragma: no cover - never called (own loop)
        raise NotImplementedError

    def run_episode(self, sim, start, seed=None) -> dict:
        sim.reset(start)
        torch.manual_seed(0 if seed is None else int(seed))
        while not sim.done:
            obs = motion_observation(sim.observed, sim.pose, sim.remaining_budget, sim.cfg)
            action, _ = self.model.predict(obs, deterministic=self.deterministic)
            apply_move(sim, action)
        return sim.summary()
