import numpy as np
import pytest
from scipy import ndimage

from mapexrl import reference
from mapexrl.grid import FREE, OCCUPIED, UNKNOWN
from mapexrl.metrics import IoUMetric, coverage, dilate, predicted_iou
from tests.conftest import random_observed, random_walls


@pytest.mark.parametrize("size", [1, 3, 5, 7])
def test_dilate_matches_scipy(rng, size):
    mask = rng.random((37, 53)) < 0.03
    want = ndimage.binary_dilation(mask, structure=np.ones((size, size), bool))
    assert np.array_equal(dilate(mask, size), want)


@pytest.mark.parametrize("seed", range(10))
def test_iou_matches_reference(seed):
    rng = np.random.default_rng(seed)
    walls = random_walls(rng, (40, 60))
    obs = random_observed(rng, walls, p_unknown=rng.uniform(0.1, 0.9))
    valid = (rng.random(walls.shape) < 0.8).astype(np.uint8) * 3
    pred = rng.random(walls.shape).astype(np.float32)
    got = IoUMetric(walls, valid).counts(pred, obs)
    iou, tp, fp, fn = reference.iou(pred >= 0.5, obs, walls, valid)
    assert (got.tp, got.fp, got.fn) == (tp, fp, fn)
    assert got.iou == pytest.approx(iou, abs=0)


def test_fully_observed_is_one():
    rng = np.random.default_rng(0)
    walls = random_walls(rng, (30, 30))
    obs = np.where(walls, OCCUPIED, FREE).astype(np.float32)
    valid = np.ones(walls.shape, np.uint8)
    garbage = rng.random(walls.shape).astype(np.float32)  # ignored: nothing is unknown
    assert predicted_iou(garbage, obs, walls, valid) == 1.0


def test_empty_prediction_by_hand():
    # 20 x 20 map; GT walls: row 2 cols 2..11 (10 cells) and row 15 cols 2..11 (10 cells).
    walls = np.zeros((20, 20), bool)
    walls[2, 2:12] = True
    walls[15, 2:12] = True
    obs = np.full((20, 20), UNKNOWN, np.float32)
    obs[0:5, :] = np.where(walls[0:5, :], OCCUPIED, FREE)   # the first wall is observed
    valid = np.ones((20, 20), np.uint8)
    pred = np.zeros((20, 20), np.float32)                   # predicts no wall at all
    r = IoUMetric(walls, valid).counts(pred, obs)
    # TP = the 10 observed wall cells (covered by their own dilation); FN = the 10 unseen ones
    assert (r.tp, r.fp, r.fn) == (10, 0, 10) and r.iou == 0.5
    # a wrong predicted wall inside the building, > 2 cells from any GT wall, is one FP
    pred[9, 5] = 1.0
    r = IoUMetric(walls, valid).counts(pred, obs)
    assert (r.tp, r.fp, r.fn) == (10, 1, 10)
    # ... but not when it is outside the building (valid 0, not a GT wall)
    valid[9, 5] = 0
    assert IoUMetric(walls, valid).counts(pred, obs).fp == 0
    # a predicted wall within 2 cells of the hidden wall covers it: 1 predicted cell -> 5 TP
    pred[9, 5] = 0
    pred[13, 4] = 1.0
    r = IoUMetric(walls, valid).counts(pred, obs)
    assert (r.tp, r.fp, r.fn) == (15, 0, 5)


def test_bool_prediction_and_shape_errors():
    walls = np.zeros((5, 5), bool)
    walls[2, 2] = True
    m = IoUMetric(walls, np.ones((5, 5), np.uint8))
    obs = np.full((5, 5), UNKNOWN, np.float32)
    assert m(walls, obs) == 1.0
    with pytest.raises(ValueError, match="do not match"):
        m(np.zeros((4, 5), bool), obs)


def test_coverage():
    obs = np.full((10, 10), UNKNOWN, np.float32)
    valid = np.zeros((10, 10), np.uint8)
    valid[:, :5] = 1
    obs[:, :2] = FREE
    obs[:, 8:] = FREE  # outside the rooms: does not count
    assert coverage(obs, valid) == pytest.approx(0.4)
    with pytest.raises(ValueError):
        coverage(obs, np.zeros_like(valid))
