import numpy as np
import pytest

from mapexrl import reference
from mapexrl.config import FrontierConfig
from mapexrl.frontiers import find_frontiers, frontier_mask
from mapexrl.grid import FREE, OCCUPIED, UNKNOWN
from tests.conftest import random_observed, random_walls


@pytest.mark.parametrize("seed", range(10))
def test_matches_reference(seed):
    rng = np.random.default_rng(seed)
    walls = random_walls(rng, (50, 70))
    obs = random_observed(rng, walls, p_unknown=rng.uniform(0.1, 0.9))
    min_cells = int(rng.integers(0, 15))
    f = find_frontiers(obs, FrontierConfig(min_cells=min_cells))
    centres, sizes, labels = reference.frontiers(obs, min_cells)
    assert np.array_equal(f.centres, centres)
    assert np.array_equal(f.sizes, sizes)
    assert np.array_equal(f.labels, labels)
    # a centre is always a frontier cell of its own group
    for k, (r, c) in enumerate(f.centres):
        assert f.labels[r, c] == k + 1


def test_no_frontier():
    obs = np.full((20, 20), FREE, np.float32)
    assert len(find_frontiers(obs)) == 0
    obs[:] = UNKNOWN
    assert len(find_frontiers(obs)) == 0  # unknown everywhere: no free cell


def test_hand_built_groups_and_size_threshold():
    obs = np.full((30, 30), FREE, np.float32)
    obs[:, 20:] = UNKNOWN        # one straight frontier of 30 cells along column 19
    obs[5:8, 5:8] = UNKNOWN      # a 3x3 unknown hole: ring of 16 frontier cells
    obs[15, 5] = UNKNOWN         # single unknown cell: ring of 8 cells, dropped (<= 10)
    obs[0:30, 10] = OCCUPIED     # occupied cells are never frontier cells
    f = find_frontiers(obs)
    assert sorted(f.sizes.tolist()) == [16, 30]
    line = f.centres[np.argmax(f.sizes)]
    assert line[1] == 19 and line[0] in (14, 15)
    assert frontier_mask(obs)[15, 4]  # the small group is still a frontier cell, just not kept
    assert f.labels[15, 4] == 0


def test_rejects_wrong_dtype():
    with pytest.raises(ValueError, match="float32"):
        find_frontiers(np.zeros((5, 5)))


def test_deterministic():
    rng = np.random.default_rng(7)
    obs = random_observed(rng, random_walls(rng, (80, 80)))
    a, b = find_frontiers(obs), find_frontiers(obs.copy())
    assert np.array_equal(a.centres, b.centres) and np.array_equal(a.labels, b.labels)


@pytest.mark.parametrize("seed", range(4))
def test_keep_out_matches_reference(seed):
    rng = np.random.default_rng(100 + seed)
    obs = random_observed(rng, random_walls(rng, (50, 70)), p_unknown=0.4)
    keep_out = np.zeros(obs.shape, bool)
    keep_out[:, : int(rng.integers(5, 40))] = True  # a band on the left, e.g. outside a building
    f = find_frontiers(obs, keep_out=keep_out)
    centres, sizes, labels = reference.frontiers(obs, 10, keep_out)
    assert np.array_equal(f.centres, centres) and np.array_equal(f.labels, labels)
    assert not (f.labels[keep_out] > 0).any()
    assert not frontier_mask(obs, keep_out)[keep_out].any()


def test_keep_out_rejects_wrong_shape():
    obs = np.full((10, 10), FREE, np.float32)
    with pytest.raises(ValueError, match="keep_out"):
        find_frontiers(obs, keep_out=np.zeros((10, 11), bool))
