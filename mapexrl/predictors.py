"""Global map predictors behind one interface (SPEC section 4).

A predictor maps the observed map (float32, free 0 / unknown 0.5 / occupied 1) to a per-cell
occupancy probability ``mean`` and an uncertainty ``variance`` on the same grid, both float32.
Known cells are copied through: their mean is the observed occupancy (0 or 1) and their
variance 0. The learned ensemble (issue 4) implements the same interface.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from .config import REPO_ROOT
from .grid import OCCUPIED, UNKNOWN


def copy_known(observed: np.ndarray, mean: np.ndarray, variance: np.ndarray) -> None:
    """Overwrite known cells in place: mean = observed occupancy, variance = 0."""
    known = observed != UNKNOWN
    mean[known] = observed[known] == OCCUPIED
    variance[known] = 0.0


class Predictor(ABC):
    """``predict(observed) -> (mean, variance)``, float32 [H, W] each, known cells copied."""

    #: short name used in result tables
    name: str = "predictor"

    @abstractmethod
    def predict(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ...

    def __call__(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.predict(observed)


class ObservedOnlyPredictor(Predictor):
    """No prediction: unknown cells are taken as free (mean 0), variance 0 everywhere.

    Unknown is mapped to 0 rather than 0.5 so that the binary prediction (mean >= 0.5) does not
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
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    noise = ndimage.gaussian_filter(rng.random(m.shape), sigma=30)
    noise = (noise - noise.min()) / max(np.ptp(noise), 1e-12)
    var = (noise * max_variance * m.building_mask).astype(np.float32)
    return FixedPredictor(np.zeros(m.shape, np.float32), var)


_ENSEMBLES: dict = {}


def ensemble(weights_dir=None) -> Predictor:
    """The learned ensemble from ``weights_dir`` (default: the committed ``weights/predictor``),
    loaded once per process and shared by every map."""
    from .prediction.ensemble import DEFAULT_WEIGHTS, EnsemblePredictor
    key = str(weights_dir or DEFAULT_WEIGHTS)
    if key not in _ENSEMBLES:
        _ENSEMBLES[key] = EnsemblePredictor(key)
        path = Path(key).resolve()
        if path != Path(DEFAULT_WEIGHTS).resolve():  # named as its spec, e.g. in study sessions
            _ENSEMBLES[key].name = "ensemble:" + str(
                path.relative_to(REPO_ROOT) if path.is_relative_to(REPO_ROOT) else path)
    return _ENSEMBLES[key]


def held_out_ensemble(m) -> Predictor:
    """For map ``m``, the ensemble trained without any floor of its building (the leakage check
    of ``python -m mapexrl.prediction.held_out``); a clear error when it has not been trained."""
    from .maps import building_of
    from .prediction.held_out import HELD_OUT_ROOT
    building = building_of(m.map_id)
    if building is None:
        raise ValueError(f"map {m.map_id} is not a KTH map of a known building: it has no "
                         f"building-held-out ensemble (use the predictor 'ensemble')")
    folder = HELD_OUT_ROOT / building
    if not (folder / "manifest.json").exists():
        raise FileNotFoundError(
            f"{folder}: no building-held-out ensemble for map {m.map_id}; train it with "
            f"python -m mapexrl.prediction.held_out --building {building} --train")
    return ensemble(folder)


#: predictor factories by name: ``name -> (map -> Predictor)``. ``ensemble:DIR`` loads the
#: ensemble of another weights folder (e.g. a building-held-out one).
PREDICTORS = {
    "observed": lambda m: ObservedOnlyPredictor(),
    "test_double": lambda m: fixed_test_double(m),
    "oracle": lambda m: FixedPredictor.oracle(m.ground_truth),
    "ensemble": lambda m: ensemble(),
    "ensemble_held_out": held_out_ensemble,
}


def make_predictor(name: str, m) -> Predictor:
    """Build the predictor registered as ``name`` for map ``m``."""
    if name.startswith("ensemble:"):
        return ensemble(name.split(":", 1)[1])
    try:
        factory = PREDICTORS[name]
    except KeyError:
        raise ValueError(f"unknown predictor {name!r}; known: {', '.join(sorted(PREDICTORS))}") from None
    return factory(m)
