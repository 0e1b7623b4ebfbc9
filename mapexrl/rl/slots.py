"""MapExRL+'s slots, observation and dense reward (issue 15; docs/deviations.md, "MapExRL+").

Torch-free: the training loop of :mod:`mapexrl.rl.plus` and the planners of
:mod:`mapexrl.rl.plus_agents` build the observation with the one function
:func:`plus_observation`.

**Slots** (:func:`union_slots`). MapExRL+ offers the union of the top ``k_prediction`` frontiers
by prediction score and the top ``k_utility`` by utility score (5 + 5, de-duplicated by frontier),
filled up to N from the next ones of the two rankings in turn. The first utility slot is always
the best-utility frontier of the whole decision (:func:`best_utility_frontier`, the
``utility_greedy`` rule's choice), also when it lies outside the robot-centred crop. No-Pred+
(``k_prediction = 0``) offers that frontier and the next N - 1 by utility score.

**Observation** (:func:`plus_observation`), a dict:

| key | dtype, shape | what |
|---|---|---|
| ``map`` | uint8 [1, 128, 128] | the robot-centred predicted mean (No-Pred+: observed map), as MapExRL's |
| ``slots`` | float32 [N, F] | per slot: :data:`SLOT_FEATURES`, rescaled to unit scale; zeros in padded slots |
| ``valid`` | float32 [N] | 1 for a slot holding a frontier, 0 for padding |
| ``budget`` | float32 [1] | B_r / B |

**Dense reward** (:func:`potential`): Phi(s) = 1000 max(0, IoU - 0.4) + B_r, the paper's reward
read at any state; the per-decision reward is ``scale * (Phi(s') - Phi(s))`` with gamma = 1, so an
episode's return is ``scale * (paper return - Phi(s_0))`` (potential-based shaping, Ng et al.
1999: the same optimal policy as the paper's sparse reward).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..simulator import paper_reward
from ..observation import IMAGE_SIZE, robot_image
from ..planners import best_utility_frontier
from ..scoring import TopN, select_top_n

#: per-slot features of the ``slots`` array, in order
SLOT_FEATURES = ("row_offset", "col_offset", "utility", "prediction", "path", "euclidean",
                 "in_prediction_top", "in_utility_top")
#: metres that map to 1 for the offsets and distances (the paper divides by the 80 m crop and by
#: the 300 m budget, which leaves them at standard deviations of 0.03-0.3)
DISTANCE_SCALE_M = 20.0
#: offsets and distances are clipped to +- this many DISTANCE_SCALE_M
DISTANCE_CLIP = 4.0


@dataclass(frozen=True)
class SlotConfig:
    """How many frontiers each ranking contributes to the N slots."""

    k_prediction: int = 5
    """Top frontiers by prediction score (0 for No-Pred+)."""
    k_utility: int = 5
    """Top frontiers by utility score; the first is always :func:`best_utility_frontier`."""


#: the slot sets of the two methods
SLOTS = {"mapexrl_plus": SlotConfig(5, 5), "no_pred_plus": SlotConfig(0, 10)}


@dataclass(frozen=True)
class PlusSlots(TopN):
    """:class:`~mapexrl.scoring.TopN` plus where each slot came from."""

    from_prediction: np.ndarray = None
    """bool [N]: among the top ``k_prediction`` by prediction score."""
    from_utility: np.ndarray = None
    """bool [N]: among the top ``k_utility`` by utility score."""


def union_slots(decision, cfg: Config = Config(), slots: SlotConfig = SLOTS["mapexrl_plus"]
                ) -> PlusSlots:
    """The N slots of a decision (module docstring); int64 indices into its frontiers, -1 pads."""
    n = cfg.scoring.top_n
    if slots.k_prediction + slots.k_utility > n:
        raise ValueError(f"k_prediction + k_utility = {slots.k_prediction + slots.k_utility} "
                         f"exceeds the {n} slots")
    in_crop = decision.candidate & decision.in_crop
    by_pred = (decision.top_n.index[decision.top_n.valid].tolist() if slots.k_prediction else [])
    best = best_utility_frontier(decision)
    by_util = [best] + [k for k in select_top_n(
        decision.utility, decision.utility, decision.centres, decision.euclidean_m, in_crop,
        decision.resolution_m, cfg.scoring).index if k >= 0 and k != best]
    chosen: list[int] = []
    for k in by_pred[:slots.k_prediction] + by_util[:slots.k_utility]:
        if k not in chosen:
            chosen.append(k)
    rest_p, rest_u = by_pred[slots.k_prediction:], by_util[slots.k_utility:]
    for i in range(max(len(rest_p), len(rest_u))):  # fill up from the two rankings in turn
        for rest in (rest_p, rest_u):
            if i < len(rest) and rest[i] not in chosen and len(chosen) < n:
                chosen.append(rest[i])
    index = np.full(n, -1, dtype=np.int64)
    index[:len(chosen)] = chosen
    top_p, top_u = set(by_pred[:slots.k_prediction]), set(by_util[:slots.k_utility])
    return PlusSlots(index=index, valid=index >= 0,
                     from_prediction=np.array([k in top_p for k in index]),
                     from_utility=np.array([k in top_u for k in index]))


def slot_features(decision, slots: PlusSlots, use_prediction: bool = True) -> np.ndarray:
    """float32 [N, F] features of :data:`SLOT_FEATURES` (module docstring); zeros in padding."""
    feats = np.zeros((len(slots.index), len(SLOT_FEATURES)), dtype=np.float32)
    scale = DISTANCE_SCALE_M / decision.resolution_m  # cells
    for i, k in enumerate(slots.index):
        if k < 0:
            continue
        rel = np.clip((decision.centres[k] - np.asarray(decision.pose)) / scale,
                      -DISTANCE_CLIP, DISTANCE_CLIP)
        feats[i] = (rel[0], rel[1], decision.utility[k],
                    decision.prediction[k] if use_prediction else 0.0,
                    min(decision.path_m[k] / DISTANCE_SCALE_M, DISTANCE_CLIP),
                    min(decision.euclidean_m[k] / DISTANCE_SCALE_M, DISTANCE_CLIP),
                    slots.from_prediction[i], slots.from_utility[i])
    return feats


def plus_observation(decision, cfg: Config = Config(), use_prediction: bool = True,
                     slots: SlotConfig | None = None) -> tuple[dict, PlusSlots]:
    """The MapExRL+ (``use_prediction``) or No-Pred+ observation of a decision (module
    docstring) and its slots; an action (a slot number) picks ``slots.index[action]``."""
    if slots is None:
        slots = SLOTS["mapexrl_plus" if use_prediction else "no_pred_plus"]
    s = union_slots(decision, cfg, slots)
    grid = decision.mean if use_prediction else decision.observed
    return ({"map": robot_image(grid, decision.pose),
             "slots": slot_features(decision, s, use_prediction),
             "valid": s.valid.astype(np.float32),
             "budget": np.float32([decision.remaining_budget / cfg.episode.budget_steps])}, s)


def empty_observation(n: int) -> dict:
    """The observation after the episode's end (its value is 0 for every learner: no slot)."""
    return {"map": np.zeros((1, IMAGE_SIZE, IMAGE_SIZE), np.uint8),
            "slots": np.zeros((n, len(SLOT_FEATURES)), np.float32),
            "valid": np.zeros(n, np.float32), "budget": np.zeros(1, np.float32)}


def potential(iou: float, remaining_budget: float, cfg: Config = Config()) -> float:
    """Phi = 1000 max(0, IoU - 0.4) + B_r: the paper's reward read at any state."""
    return paper_reward(iou, remaining_budget, cfg.episode)


def state_potential(sim, decision=None) -> float:
    """Phi at a decision (its IoU and B_r) or, after the episode's end, Phi of the final state
    (which is the simulator's paper reward)."""
    if decision is not None:
        return potential(decision.iou, decision.remaining_budget, sim.cfg)
    if not sim.done:
        raise ValueError("state_potential without a decision needs an ended episode")
    return potential(sim.final_iou, sim.remaining_budget, sim.cfg)
