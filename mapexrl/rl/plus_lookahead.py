"""MapExRL+ (lookahead) and No-Pred+ (lookahead): the successors' slot policy with two more
features per slot, each frontier's lookahead score (issue 15, session 14; docs/deviations.md).

The lookahead planners (:mod:`mapexrl.lookahead`) showed that "drive there in an imagined copy of
the building and count the cells revealed per step" ranks frontiers better than the utility
score: on the held-out-building validation the optimistic imagined map beat the best-utility rule
by +15.9. This module hands those scores to the learned policy as slot features, so that it can
learn when to trust them (and, for MapExRL+, when the predicted walls help):

| feature | what |
|---|---|
| ``lookahead_optimistic`` | the slot's score on the optimistic imagined map (unknown = free), ÷ the best valid slot's |
| ``lookahead_predicted`` | the same on the predicted imagined map (walls where the ensemble mean >= its plain cut, ``Predictor.plain_cut``); 0 for No-Pred+ |

The scores are :func:`mapexrl.imagined.lookahead_scores` at horizon 1 (drive there, then stop),
divided by the decision's best, so that they lie in [0, 1] like the utility feature. They follow
the 8 features of :data:`mapexrl.rl.slots.SLOT_FEATURES` in the ``slots`` array.

The networks are those of :mod:`mapexrl.rl.plus_nets` with the wider per-slot input
(:func:`widen`). A policy file of this kind has its own format (:data:`FORMAT`), which
MapExRL+'s loader refuses; :class:`MapExRLPlusLookaheadPlanner` reads it. The registry names the
planners ``mapexrl_plus_lookahead`` and ``no_pred_plus_lookahead`` (Table II rows;
``python -m mapexrl evaluate --methods mapexrl_plus_lookahead``); ``python -m mapexrl train
mapexrl_plus_lookahead`` trains one with the ``lookahead`` profile.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..artifacts import POLICY_FILE, POLICY_ROOT
from ..config import Config
from ..imagined import ImaginedSimulator, imagined_walls, lookahead_scores
from ..planners import Planner
from .policy_files import read_policy
from .plus_nets import SlotActor, SlotEncoder, SlotNet, SlotQNet, as_batch, chosen_slot, slot_head
from .slots import SLOT_FEATURES, SlotConfig, plus_observation

#: the imagined maps of the two features, in order
LOOKAHEAD_KINDS = ("optimistic", "predicted")
LOOKAHEAD_FEATURES = tuple(f"lookahead_{k}" for k in LOOKAHEAD_KINDS)
#: per-slot features of a lookahead policy's ``slots`` array
FEATURES = SLOT_FEATURES + LOOKAHEAD_FEATURES
HORIZON = 1
FORMAT = "mapexrl_plus_lookahead/1"
#: the teachers a lookahead run may start from: the best-utility rule, or the best optimistic
#: lookahead score among the slots (ties: the rule's slot)
TEACHERS = ("utility", "lookahead_optimistic")


class LookaheadFeatures:
    """Per-slot lookahead scores of decisions; one imagined simulator per real simulator."""

    def __init__(self, horizon: int = HORIZON):
        self.horizon = horizon
        self._isims: dict[int, ImaginedSimulator] = {}

    def raw(self, decision, index: np.ndarray, use_prediction: bool) -> np.ndarray:
        """float64 [N, 2]: the slots' (``index``, -1 pads) cells revealed per step on each imagined
        map of :data:`LOOKAHEAD_KINDS`; 0 in padding, and in the predicted column without
        prediction."""
        sim = decision.sim
        isim = self._isims.get(id(sim))
        if isim is None or isim.real is not sim:
            isim = self._isims[id(sim)] = ImaginedSimulator(sim)
        out = np.zeros((len(index), len(LOOKAHEAD_KINDS)))
        ok = index >= 0
        for j, kind in enumerate(LOOKAHEAD_KINDS):
            if kind == "predicted" and not use_prediction:
                continue
            isim.imagine(imagined_walls(sim, decision, kind))
            out[ok, j] = lookahead_scores(isim, decision, index[ok], self.horizon)[:, -1]
        return out


def relative(raw: np.ndarray) -> np.ndarray:
    """float32: each column divided by its maximum (0 where the maximum is 0)."""
    top = raw.max(axis=0, keepdims=True)
    return np.where(top > 0, raw / np.where(top > 0, top, 1.0), 0.0).astype(np.float32)


def lookahead_observation(decision, features: LookaheadFeatures, cfg: Config = Config(),
                          use_prediction: bool = True, slots: SlotConfig | None = None):
    """:func:`~mapexrl.rl.slots.plus_observation` with the lookahead features appended to each
    slot's row (module docstring); returns the observation and the slots."""
    obs, s = plus_observation(decision, cfg, use_prediction, slots)
    extra = relative(features.raw(decision, s.index, use_prediction))
    obs["slots"] = np.concatenate([obs["slots"], extra], axis=1)
    return obs, s


def teacher_choice(obs: dict, rule: int, teacher: str) -> int:
    """The teacher's slot: ``rule`` (the best-utility rule's slot) for ``"utility"``; for
    ``"lookahead_optimistic"`` the valid slot with the best optimistic score, the rule's on a tie."""
    if teacher == "utility":
        return rule
    if teacher != "lookahead_optimistic":
        raise ValueError(f"teacher must be one of {TEACHERS}, got {teacher!r}")
    col = obs["slots"][:, FEATURES.index("lookahead_optimistic")]
    score = np.where(obs["valid"] > 0.5, col, -np.inf)
    best = int(np.argmax(score))
    return rule if score[rule] >= score[best] else best


class LookaheadEncoder(SlotEncoder):
    """:class:`~mapexrl.rl.plus_nets.SlotEncoder` whose slot rows have ``extra`` more features."""

    def __init__(self, channels, map_features: int, extra: int):
        super().__init__(tuple(channels), map_features)
        self.out_dim += extra


def widen(net: SlotNet, channels, map_features: int, hidden) -> SlotNet:
    """``net`` with a new encoder and head that read the :data:`LOOKAHEAD_FEATURES` too (freshly
    initialised; the number of outputs per slot is kept)."""
    net.encoder = LookaheadEncoder(channels, map_features, len(LOOKAHEAD_FEATURES))
    net.head = slot_head(net.encoder.out_dim, tuple(hidden), net.head[-1].out_features)
    return net


def build_net(cls: type, channels, map_features: int, hidden) -> SlotNet:
    """A slot network of class ``cls`` that reads the lookahead features."""
    return widen(cls(channels=tuple(channels), map_features=map_features, hidden=tuple(hidden)),
                 channels, map_features, hidden)


def load_lookahead_policy(path: str | Path) -> tuple[torch.nn.Module, dict]:
    """The network of an exported lookahead policy and the file's contents; clear errors for a
    missing or foreign file."""
    def build(saved: dict) -> torch.nn.Module:
        kind, key = (SlotActor, "actor") if saved["algorithm"] == "sac" else (SlotQNet, "q")
        net = build_net(kind, **saved["net"])
        net.load_state_dict(saved["weights"][key])
        return net

    return read_policy(path, FORMAT, "MapExRL+ (lookahead) policy",
                       f"no trained policy at {path}: train it with python -m mapexrl.rl.plus "
                       f"<variant> --profile lookahead --out {Path(path).parent}", build)


class MapExRLPlusLookaheadPlanner(Planner):
    """MapExRL+ (lookahead): the MapExRL+ observation plus both lookahead features.

    Args:
        path: the exported policy (default ``weights/policies/mapexrl_plus_lookahead/policy.pt``).
        cfg: the configuration the observation is built with.
    """

    name = "mapexrl_plus_lookahead"
    uses_prediction = True

    def __init__(self, path: str | Path | None = None, cfg: Config = Config()):
        self.policy_path = Path(path or POLICY_ROOT / self.name / POLICY_FILE)
        self.net, saved = load_lookahead_policy(self.policy_path)
        if saved["variant"] != self.base:
            raise ValueError(f"{self.policy_path}: a policy of {saved['variant']}, not of {self.base}")
        self.algorithm = saved["algorithm"]
        self.slots = SlotConfig(**saved["slots"])
        self.cfg = cfg
        self.features = LookaheadFeatures(saved.get("horizon", HORIZON))

    base = "mapexrl_plus"

    def choose(self, decision) -> int:
        obs, slots = lookahead_observation(decision, self.features, self.cfg,
                                           self.uses_prediction, self.slots)
        b = as_batch(obs)
        with torch.no_grad():
            scores = self.net(b)[0] if self.algorithm == "sac" else self.net(b)
            return int(slots.index[int(chosen_slot(scores, b["valid"])[0])])


class NoPredPlusLookaheadPlanner(MapExRLPlusLookaheadPlanner):
    """No-Pred+ (lookahead): the No-Pred+ observation plus the optimistic lookahead feature (the
    predicted one is 0)."""

    name = "no_pred_plus_lookahead"
    uses_prediction = False
    base = "no_pred_plus"
