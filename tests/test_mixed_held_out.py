"""benchmarks.mixed_held_out: the mixture's moments and its bad weights."""
import numpy as np
import pytest

from benchmarks.mixed_held_out import MixedPredictor
from mapexrl.grid import UNKNOWN
from mapexrl.predictors import FixedPredictor


def test_mixture_mean_and_variance():
    obs = np.full((4, 6), UNKNOWN, np.float32)
    a = FixedPredictor(np.full(obs.shape, 0.2, np.float32), 0.01)
    b = FixedPredictor(np.full(obs.shape, 0.6, np.float32), 0.04)
    mean, var = MixedPredictor([a, b], [0.75, 0.25]).predict(obs)
    assert mean == pytest.approx(np.full(obs.shape, 0.3), abs=1e-6)
    # 0.75 (0.01 + 0.04) + 0.25 (0.04 + 0.36) - 0.09
    assert var == pytest.approx(np.full(obs.shape, 0.0475), abs=1e-6)


def test_bad_weights_are_named():
    a = FixedPredictor(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="mixture weights"):
        MixedPredictor([a, a], [0.7, 0.7])
