"""Frontier planners behind one interface (the RL policies implement it too).

A planner looks at a :class:`~mapexrl.simulator.Decision` and returns the index of the frontier
to visit. :func:`run_episode` is the one loop every method shares.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable

from pathlib import Path

import numpy as np

from .config import POLICY_FILE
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


#: planners by name; the trained policies register here too (mapexrl.policies)
#: name -> zero-argument factory (a Planner class, or a lazy loader of a trained policy)
PLANNERS: dict[str, Callable[[], Planner]] = {
    NearestFrontier.name: NearestFrontier,
    RandomFrontier.name: RandomFrontier,
    MapExPlanner.name: MapExPlanner,
}


def _policy(cls_name: str, variant: str):
    """Lazy factory of a trained policy (importing SB3/torch only when asked for); with
    ``policy_dir`` it loads ``<policy_dir>/<variant>/policy.pt`` instead of the committed one."""
    def make(policy_dir=None):
        from . import policies
        path = Path(policy_dir) / variant / POLICY_FILE if policy_dir else None
        return getattr(policies, cls_name)(path)
    make.__name__ = cls_name
    return make


#: trained policies, loaded from their committed weights (mapexrl.policies)
TRAINED = ("mapexrl", "no_pred", "motion_primitive")
PLANNERS.update({"mapexrl": _policy("SACFrontierPlanner", "mapexrl"),
                 "no_pred": _policy("NoPredPlanner", "no_pred"),
                 "motion_primitive": _policy("MotionPrimitivePolicy", "motion_primitive")})


def missing_policy(name: str, policy_dir=None) -> Path | None:
    """For a trained method whose weights file is absent, that file's path; None otherwise."""
    if name not in TRAINED:
        return None
    from .config import REPO_ROOT
    root = Path(policy_dir) if policy_dir else REPO_ROOT / "weights" / "policies"
    path = root / name / POLICY_FILE
    return None if path.exists() else path


def make_planner(name: str, policy_dir=None) -> Planner:
    """The planner registered as ``name``, or ``"package.module:ClassName"`` for a planner of
    your own (a :class:`Planner` subclass constructible without arguments). ``policy_dir``: a
    folder of trained policies (``<dir>/<variant>/policy.pt``) to use instead of the committed
    weights (e.g. those of the quick profile)."""
    if ":" in name:
        import importlib
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"cannot load planner {name!r}: {exc}") from None
        if not (isinstance(cls, type) and issubclass(cls, Planner)):
            raise ValueError(f"{name!r} is not a mapexrl.planners.Planner subclass")
        return cls()
    if name in TRAINED and policy_dir is not None:
        return PLANNERS[name](policy_dir)
    try:
        return PLANNERS[name]()
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(sorted(PLANNERS))} "
                         f"(or package.module:ClassName)") from None
