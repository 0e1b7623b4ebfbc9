"""Global map predictors behind one interface (SPEC section 4).

A predictor maps the observed map (float32, free 0 / unknown 0.5 / occupied 1) to a per-cell
occupancy probability ``mean`` and an uncertainty ``variance`` on the same grid, both float32.
Known cells are copied through: their mean is the observed occupancy (0 or 1) and their
variance 0. The learned ensemble (:class:`mapexrl.prediction.ensemble.EnsemblePredictor`)
implements the same interface; :mod:`mapexrl.registry` builds every predictor by name.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from scipy import ndimage

from .grid import OCCUPIED, UNKNOWN
from .walls import predicted_walls


def copy_known(observed: np.ndarray, mean: np.ndarray, variance: np.ndarray) -> None:
    """Overwrite known cells in place: mean = observed occupancy, variance = 0."""
    known = observed != UNKNOWN
    mean[known] = observed[known] == OCCUPIED
    variance[known] = 0.0


class Predictor(ABC):
    """``predict(observed) -> (mean, variance)``, float32 [H, W] each, known cells copied."""

    #: short name used in result tables
    name: str = "predictor"
    #: the binary predicted map of the IoU (SPEC section 5) counts mean >= this as a wall ...
    wall_threshold: float = 0.5
    #: ... under this rule of :mod:`mapexrl.walls` (``threshold``: the plain cut; ``ridge``: the
    #: cut kept on the ridges of the mean)
    wall_rule: str = "threshold"
    #: the threshold of a plain cut for the uses that need solid walls (the lookahead's imagined
    #: building and its error weights); None: ``wall_threshold`` (see :attr:`plain_cut`)
    plain_wall_threshold: float | None = None

    @abstractmethod
    def predict(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ...

    def __call__(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.predict(observed)

    def walls(self, mean: np.ndarray) -> np.ndarray:
        """bool [H, W]: the walls of the binary predicted map of ``mean`` (this predictor's
        threshold and rule; known cells are the metric's to take from the observed map)."""
        return predicted_walls(mean, self.wall_threshold, self.wall_rule)

    @property
    def plain_cut(self) -> float:
        """mean >= this is a solid wall where a use needs the plain cut rather than the metric's
        rule: ``plain_wall_threshold`` where set (an ensemble whose rule thins the walls keeps
        the plain cut it was calibrated with before), else ``wall_threshold``."""
        return self.wall_threshold if self.plain_wall_threshold is None else self.plain_wall_threshold


class ObservedOnlyPredictor(Predictor):
    """No prediction: unknown cells are taken as free (mean 0), variance 0 everywhere.

    Unknown is mapped to 0 rather than 0.5 so that the binary prediction (mean >= ``wall_threshold``) does not
    turn every unknown cell into a wall.
    """

    name = "observed"

    def predict(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = (observed == OCCUPIED).astype(np.float32)
        return mean, np.zeros_like(mean)


class FixedPredictor(Predictor):
    """Deterministic test double: returns a fixed prior (mean, variance) with known cells copied.

    With ``mean`` = the ground-truth walls it is an oracle; with a hand-made ``variance`` it
    steers uncertainty-driven planners in tests; it costs only two array copies, so timing
    benchmarks measure the rest of the code.
    """

    name = "fixed"

    def __init__(self, mean: np.ndarray, variance: np.ndarray | float = 0.0):
        self.mean = np.asarray(mean, dtype=np.float32)
        var = np.broadcast_to(np.asarray(variance, dtype=np.float32), self.mean.shape)
        if (var < 0).any():
            raise ValueError("variance must be >= 0")
        self.variance = np.ascontiguousarray(var)

    def predict(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if observed.shape != self.mean.shape:
            raise ValueError(f"observed map {observed.shape} does not match the predictor's "
                             f"{self.mean.shape}")
        mean, var = self.mean.copy(), self.variance.copy()
        copy_known(observed, mean, var)
        return mean, var

    @classmethod
    def oracle(cls, ground_truth: np.ndarray, variance: float = 0.25) -> "FixedPredictor":
        """Mean = the ground-truth walls; a constant variance on unknown cells."""
        return cls(ground_truth.astype(np.float32), variance)


def fixed_test_double(m, seed: int = 0, max_variance: float = 0.25) -> FixedPredictor:
    """A deterministic, informative test double for a map: predicts no walls (mean 0) and a
    smooth seeded variance field over the building (up to ``max_variance``), so that
    uncertainty-driven planners have something to follow while only our own code is timed."""
    rng = np.random.default_rng(seed)
    noise = ndimage.gaussian_filter(rng.random(m.shape), sigma=30)
    noise = (noise - noise.min()) / max(np.ptp(noise), 1e-12)
    var = (noise * max_variance * m.building_mask).astype(np.float32)
    return FixedPredictor(np.zeros(m.shape, np.float32), var)
