"""MapExRL+ and No-Pred+ behind the :class:`~mapexrl.planners.Planner` interface
(:mod:`mapexrl.registry` names them ``mapexrl_plus`` and ``no_pred_plus``).

They read the observation of :func:`mapexrl.rl.slots.plus_observation`, the one the training
loop of :mod:`mapexrl.rl.plus` builds, and pick the valid slot with the highest actor mean (SAC)
or Q-value (the DQN fallback): deterministic.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..artifacts import policy_path
from ..config import Config
from ..planners import Planner
from .plus_nets import SlotActor, SlotQNet, as_batch, chosen_slot
from .policy_files import read_policy
from .slots import SlotConfig, plus_observation

FORMAT = "mapexrl_plus/1"


def load_plus_policy(path: str | Path) -> tuple[torch.nn.Module, dict]:
    """The network of an exported MapExRL+ policy file and the file's contents; clear errors
    for a missing or foreign file."""
    def build(saved: dict) -> torch.nn.Module:
        kind, key = (SlotActor, "actor") if saved["algorithm"] == "sac" else (SlotQNet, "q")
        net = kind(**saved["net"])
        net.load_state_dict(saved["weights"][key])
        return net

    return read_policy(path, FORMAT, "MapExRL+ policy",
                       f"no trained policy at {path}: train it with python -m mapexrl.rl.plus "
                       f"<variant> --out {Path(path).parent}", build)


class MapExRLPlusPlanner(Planner):
    """MapExRL+: the slot-structured policy over the union slots (predicted map in the image).

    Args:
        path: the exported policy (default ``weights/policies/mapexrl_plus/policy.pt``).
        cfg: the configuration the observation is built with.
    """

    name = "mapexrl_plus"
    uses_prediction = True
    use_prediction = True

    def __init__(self, path: str | Path | None = None, cfg: Config = Config()):
        self.net, saved = load_plus_policy(path or policy_path(self.name))
        self.algorithm = saved["algorithm"]
        self.slots = SlotConfig(**saved["slots"])
        self.cfg = cfg

    def choose(self, decision) -> int:
        obs, slots = plus_observation(decision, self.cfg, self.use_prediction, self.slots)
        b = as_batch(obs)
        with torch.no_grad():
            scores = self.net(b)[0] if self.algorithm == "sac" else self.net(b)
            return int(slots.index[int(chosen_slot(scores, b["valid"])[0])])


class NoPredPlusPlanner(MapExRLPlusPlanner):
    """No-Pred+: the observed map in the image, slots by utility score, prediction scores zeroed."""

    name = "no_pred_plus"
    uses_prediction = False
    use_prediction = False
