import numpy as np
import pytest

from mapexrl.grid import FREE, OCCUPIED, UNKNOWN
from mapexrl.artifacts import HELD_OUT_ROOT, PREDICTOR_WEIGHTS
from mapexrl.predictors import FixedPredictor, ObservedOnlyPredictor, fixed_test_double
from mapexrl.registry import PREDICTORS, make_predictor, parse_predictor
from tests.conftest import random_observed, random_walls


class _Map:  # the few attributes the factories read
    def __init__(self, walls):
        self.ground_truth = walls
        self.shape = walls.shape
        self.building_mask = np.ones(walls.shape, bool)


@pytest.mark.parametrize("name", sorted(PREDICTORS))
def test_interface_contract(name, rng):
    if name == "ensemble":
        if not (PREDICTOR_WEIGHTS / "manifest.json").exists():
            pytest.skip("no committed ensemble weights (tests/test_prediction.py covers a tiny one)")
    m = _Map(random_walls(rng, (40, 50)))
    if name == "ensemble_held_out":  # one ensemble per building: a map of a held-out one
        if not (HELD_OUT_ROOT / "50052748" / "manifest.json").exists():
            pytest.skip("no committed held-out ensemble (tests/test_prediction.py covers one)")
        m.map_id = "50052750"
    obs = random_observed(rng, m.ground_truth, 0.5)
    p = make_predictor(name, m)
    mean, var = p.predict(obs)
    assert mean.shape == obs.shape and var.shape == obs.shape
    assert mean.dtype == np.float32 and var.dtype == np.float32
    assert (var >= 0).all() and (mean >= 0).all() and (mean <= 1).all()
    known = obs != UNKNOWN
    assert np.array_equal(mean[known], (obs[known] == OCCUPIED).astype(np.float32))
    assert (var[known] == 0).all()
    m2, v2 = p.predict(obs.copy())  # deterministic
    assert np.array_equal(mean, m2) and np.array_equal(var, v2)


def test_observed_only_predicts_unknown_as_free():
    obs = np.full((4, 4), UNKNOWN, np.float32)
    obs[0, 0] = OCCUPIED
    mean, var = ObservedOnlyPredictor().predict(obs)
    assert mean[0, 0] == 1 and mean[1:, 1:].max() == 0 and var.max() == 0


def test_fixed_predictor_keeps_prior_on_unknown():
    prior = np.full((5, 5), 0.7, np.float32)
    p = FixedPredictor(prior, 0.2)
    obs = np.full((5, 5), UNKNOWN, np.float32)
    obs[2, 2] = FREE
    mean, var = p.predict(obs)
    assert mean[0, 0] == pytest.approx(0.7) and var[0, 0] == pytest.approx(0.2)
    assert mean[2, 2] == 0 and var[2, 2] == 0
    with pytest.raises(ValueError, match="does not match"):
        p.predict(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match=">= 0"):
        FixedPredictor(prior, -1.0)
    with pytest.raises(ValueError, match="unknown predictor"):
        make_predictor("lama", None)


def test_test_double_is_seeded():
    m = _Map(np.zeros((60, 60), bool))
    a, b, c = fixed_test_double(m, 0), fixed_test_double(m, 0), fixed_test_double(m, 1)
    assert np.array_equal(a.variance, b.variance) and not np.array_equal(a.variance, c.variance)
    assert a.variance.max() == pytest.approx(0.25, rel=1e-5)
