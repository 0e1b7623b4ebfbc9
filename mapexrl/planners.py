"""Frontier planners behind one interface (the RL policies of :mod:`mapexrl.rl.agents` implement
it too), and the rule planners.

A planner looks at a :class:`~mapexrl.simulator.Decision` and returns the index of the frontier
to visit. :func:`run_episode` is the one loop every method shares. A planner of your own is a
:class:`Planner` subclass: pass it to ``evaluate --methods package.module:ClassName``, or add it
to :data:`RULES` to give it a name (:mod:`mapexrl.registry` builds every method by name).

| name | rule |
|---|---|
| ``nearest`` | the candidate nearest to the robot (Euclidean) |
| ``random`` | a uniform one of MapExRL's N slots (top-N by prediction score) |
| ``mapex`` | the candidate with the best MapEx score (variance seen / Euclidean distance) |
| ``utility_greedy`` | the candidate with the best utility score (No-Pred's slot 0) |
| ``prediction_greedy`` | the candidate with the best prediction score (MapExRL's slot 0) |
| ``random_utility_top_n`` | a uniform one of No-Pred's N slots (top-N by utility score) |
"""
from __future__ import annotations

from abc import ABC, abstractmethod
import numpy as np

from .observation import decision_slots
from .simulator import Decision, Simulator


class Planner(ABC):
    """Picks a candidate frontier at each decision."""

    #: name used on the command line and in result tables
    name: str = "planner"
    #: whether the planner reads the predicted map (informational; the IoU always uses it)
    uses_prediction: bool = False

    def reset(self, seed: int | None = None) -> None:
        """Called at the start of every episode with the episode's seed."""

    @abstractmethod
    def choose(self, decision: Decision) -> int:
        """Index (into ``decision.frontiers``) of a frontier with ``decision.candidate`` True."""


class NearestFrontier(Planner):
    """The candidate frontier nearest to the robot by Euclidean distance (Yamauchi 1997)."""

    name = "nearest"

    def choose(self, decision: Decision) -> int:
        d = np.where(decision.candidate, decision.euclidean_m, np.inf)
        return int(np.argmin(d))


class RandomFrontier(Planner):
    """A uniformly random one of the top-N slots (seeded per episode)."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def choose(self, decision: Decision) -> int:
        slots = decision.top_n.index[decision.top_n.valid]
        return int(slots[self.rng.integers(len(slots))])


class MapExPlanner(Planner):
    """MapEx (Ho et al. 2024): the candidate maximising the variance seen by a probabilistic
    raycast on the predicted map, divided by the Euclidean distance."""

    name = "mapex"
    uses_prediction = True

    def choose(self, decision: Decision) -> int:
        return int(np.argmax(decision.mapex_score))


def best_utility_frontier(decision: Decision) -> int:
    """Index of the candidate frontier with the highest utility score (the first among ties)."""
    return int(np.argmax(np.where(decision.candidate, decision.utility, -np.inf)))


class UtilityGreedy(Planner):
    """The candidate with the highest utility score (unknown cells seen on the observed map per
    metre of A* path): slot 0 of No-Pred's slot set, without learning."""

    name = "utility_greedy"

    def choose(self, decision: Decision) -> int:
        return best_utility_frontier(decision)


class PredictionGreedy(Planner):
    """The candidate with the highest prediction score (variance seen on the predicted map per
    metre of A* path): slot 0 of MapExRL's slot set, without learning."""

    name = "prediction_greedy"
    uses_prediction = True

    def choose(self, decision: Decision) -> int:
        return int(np.argmax(np.where(decision.candidate, decision.prediction, -np.inf)))


class RandomUtilityTopN(RandomFrontier):
    """A uniformly random one of No-Pred's N slots (top-N by utility score; seeded per
    episode): the counterpart of ``random``, which draws from MapExRL's slots."""

    name = "random_utility_top_n"

    def choose(self, decision: Decision) -> int:
        slots = decision_slots(decision, use_prediction=False)
        idx = slots.index[slots.valid]
        return int(idx[self.rng.integers(len(idx))])


def run_episode(sim: Simulator, planner: Planner, start, seed: int | None = None,
                on_decision=None) -> dict:
    """Run one episode from ``start``; returns the simulator's summary.

    ``on_decision(sim, decision)``, when given, is called at every decision before the planner
    chooses (e.g. to take snapshots of the observed map).
    """
    planner.reset(seed)
    if hasattr(planner, "run_episode"):  # a policy with its own step loop (motion primitives)
        return planner.run_episode(sim, start, seed)
    sim.reset(start)
    while True:
        decision = sim.decide()
        if decision is None:
            break
        if on_decision is not None:
            on_decision(sim, decision)
        k = planner.choose(decision)
        sim.drive(decision, k)
    return sim.summary()


#: the rule planners by name (constructible without arguments)
RULES: dict[str, type[Planner]] = {cls.name: cls for cls in (
    NearestFrontier, RandomFrontier, MapExPlanner, UtilityGreedy, PredictionGreedy,
    RandomUtilityTopN)}
