import numpy as np
import pytest

from mapexrl import reference
from mapexrl.config import ScoringConfig
from mapexrl.grid import FREE, OCCUPIED, UNKNOWN
from mapexrl.scoring import FrontierRaycaster, min_max, select_top_n, total_variance
from tests.conftest import random_observed, random_walls


@pytest.mark.parametrize("rule", ["per_cell", "accumulate"])
@pytest.mark.parametrize("seed", range(6))
def test_raycasts_match_reference(seed, rule):
    rng = np.random.default_rng(seed)
    walls = random_walls(rng, (45, 55))
    obs = random_observed(rng, walls, p_unknown=rng.uniform(0.2, 0.8))
    mean = rng.random(walls.shape).astype(np.float32) * rng.uniform(0.1, 0.6)
    mean[obs != UNKNOWN] = (obs[obs != UNKNOWN] == OCCUPIED)
    var = (rng.random(walls.shape) * 0.25).astype(np.float32)
    var[obs != UNKNOWN] = 0
    if rule == "per_cell":  # some cells above the threshold inside unknown space
        mean[(rng.random(walls.shape) < 0.05) & (obs == UNKNOWN)] = 0.85
    cfg = ScoringConfig(n_beams=int(rng.integers(20, 300)), range_m=float(rng.uniform(1, 4)),
                        prediction_stop_rule=rule)
    rc = FrontierRaycaster(walls.shape, cfg)
    centres = np.argwhere(obs == FREE)[rng.integers(0, (obs == FREE).sum(), 12)]
    unknown, visible_var = rc.visible(obs, mean, var, centres)
    _, _, visited = rc.raycast(obs, mean, var, centres)
    for k, f in enumerate(centres):
        assert unknown[k] == reference.visible_unknown(obs, f, rc.dr, rc.dc, rc.steps)
        assert visible_var[k] == pytest.approx(
            reference.visible_variance(mean, var, f, rc.dr, rc.dc, rc.steps, 0.8, rule), rel=1e-9)
        seen = reference.prediction_raycast(mean, f, rc.dr, rc.dc, rc.steps, 0.8, rule)
        assert visited[k, 0] == len(seen)
        assert visited[k, 1] == sum(obs[r, c] == UNKNOWN for r, c in seen)
    # the stamp buffer carries over calls: a second call gives the same numbers
    u2, v2 = rc.visible(obs, mean, var, centres)
    assert np.array_equal(unknown, u2) and np.array_equal(visible_var, v2)
    # stacked fields are summed in one pass, each as if alone
    total = total_variance(obs, mean)
    u3, sums = rc.visible(obs, mean, np.stack([var, total]), centres)
    assert sums.shape == (len(centres), 2) and np.array_equal(u3, unknown)
    assert np.array_equal(sums[:, 0], visible_var)
    for k, f in enumerate(centres):
        assert sums[k, 1] == pytest.approx(
            reference.visible_variance(mean, total, f, rc.dr, rc.dc, rc.steps, 0.8, rule), rel=1e-9)


def test_total_variance():
    obs = np.array([[UNKNOWN, UNKNOWN, FREE, OCCUPIED]], np.float32)
    mean = np.array([[0.5, 0.1, 0.3, 1.0]], np.float32)
    assert np.allclose(total_variance(obs, mean), [[0.25, 0.09, 0.0, 0.0]])
    with pytest.raises(ValueError, match="prediction_uncertainty"):
        FrontierRaycaster(obs.shape, ScoringConfig(prediction_uncertainty="entropy"))


def test_hand_built_raycast():
    # 1 x 12 corridor: robot-free cells 0..3 known, 4..11 unknown; a wall at 8 in the mean map
    obs = np.full((1, 12), UNKNOWN, np.float32)
    obs[0, :4] = FREE
    mean = np.zeros((1, 12), np.float32)
    mean[0, 8] = 0.9
    var = np.zeros((1, 12), np.float32)
    var[0, 4:] = 0.1
    rc = FrontierRaycaster(obs.shape, ScoringConfig(n_beams=4, range_m=1.0))  # 10 cells
    unknown, visible_var = rc.visible(obs, mean, var, np.array([[0, 3]]))
    assert unknown[0] == 8  # cells 4..11, unknown is transparent
    assert visible_var[0] == pytest.approx(0.5)  # cells 4..8: the beam stops at the 0.9 cell
    # two 0.45 cells: the per-cell rule (default) sees through them to the end of the range ...
    mean[0, 8] = 0
    mean[0, 5] = mean[0, 6] = 0.45
    _, visible_var = rc.visible(obs, mean, var, np.array([[0, 3]]))
    assert visible_var[0] == pytest.approx(0.8)  # cells 4..11
    # ... the accumulating rule stops the beam at the second one
    acc = FrontierRaycaster(obs.shape, ScoringConfig(n_beams=4, range_m=1.0,
                                                     prediction_stop_rule="accumulate"))
    _, visible_var = acc.visible(obs, mean, var, np.array([[0, 3]]))
    assert visible_var[0] == pytest.approx(0.3)  # cells 4, 5, 6
    # a blurry mean (0.25 on every unknown cell): the accumulating beam to the right dies at its
    # 4th cell (sum 1.0), the per-cell one runs to the end of the range; cells: centre + the
    # 3 known cells to the left + those to the right
    mean[0, 4:] = 0.25
    assert acc.raycast(obs, mean, var, np.array([[0, 3]]))[2][0].tolist() == [1 + 3 + 4, 4]
    assert rc.raycast(obs, mean, var, np.array([[0, 3]]))[2][0].tolist() == [1 + 3 + 8, 8]
    with pytest.raises(ValueError, match="prediction_stop_rule"):
        FrontierRaycaster(obs.shape, ScoringConfig(prediction_stop_rule="sum"))


def test_min_max():
    assert np.allclose(min_max(np.array([2.0, 4.0, 3.0])), [0, 1, 0.5])
    assert np.array_equal(min_max(np.array([5.0, 5.0])), [1.0, 1.0])
    assert len(min_max(np.array([]))) == 0


def _select(pred, util, centres, n=3, radius=5.0):
    centres = np.asarray(centres)
    return select_top_n(np.asarray(pred, float), np.asarray(util, float), centres,
                        np.hypot(centres[:, 0], centres[:, 1]) * 0.1, np.ones(len(pred), bool),
                        0.1, ScoringConfig(top_n=n, dedup_radius_m=radius))


def test_top_n_orders_by_prediction_and_pads():
    t = _select([0.2, 0.9, 0.5], [0, 0, 0], [[0, 0], [0, 100], [0, 200]], n=5)
    assert t.index.tolist() == [1, 2, 0, -1, -1]
    assert t.valid.tolist() == [True, True, True, False, False]


def test_top_n_dedup_cases():
    # close (3 m) and both scores within 0.01: one dropped
    t = _select([0.9, 0.895, 0.1], [0.5, 0.505, 0.1], [[0, 0], [0, 30], [0, 300]])
    assert t.index.tolist() == [0, 2, -1]
    # close but utility differs by 0.02: both kept
    t = _select([0.9, 0.895, 0.1], [0.5, 0.52, 0.1], [[0, 0], [0, 30], [0, 300]])
    assert t.index.tolist() == [0, 1, 2]
    # same scores but 6 m apart: both kept
    t = _select([0.9, 0.9, 0.1], [0.5, 0.5, 0.1], [[0, 0], [0, 60], [0, 300]])
    assert t.index.tolist() == [0, 1, 2]
    # not candidates are never selected
    t = select_top_n(np.array([1.0, 0.5]), np.zeros(2), np.array([[0, 0], [0, 100]]),
                     np.zeros(2), np.array([False, True]), 0.1, ScoringConfig(top_n=2))
    assert t.index.tolist() == [1, -1]
