"""Shared fixtures: small hand-built and random maps, and the KTH maps when present."""
from __future__ import annotations

import numpy as np
import pytest

from mapexrl import maps
from mapexrl.grid import FREE, OCCUPIED, UNKNOWN


def kth_available() -> bool:
    return len(maps.available_maps()) > 0


requires_kth = pytest.mark.skipif(not kth_available(),
                                  reason="KTH maps not found (set MAPEXRL_DATA)")


def random_walls(rng: np.random.Generator, shape=(48, 64), density=0.08, rooms=True) -> np.ndarray:
    """Random wall grid: scattered wall cells plus a few straight wall segments with gaps."""
    walls = rng.random(shape) < density
    if rooms:
        for _ in range(4):
            if rng.random() < 0.5:
                r = rng.integers(0, shape[0])
                a, b = sorted(rng.integers(0, shape[1], 2))
                walls[r, a:b] = True
            else:
                c = rng.integers(0, shape[1])
                a, b = sorted(rng.integers(0, shape[0], 2))
                walls[a:b, c] = True
    return walls


def random_observed(rng: np.random.Generator, walls: np.ndarray, p_unknown=0.4) -> np.ndarray:
    """An observed map consistent with ``walls``: blobs of unknown, the rest revealed."""
    from scipy import ndimage
    noise = ndimage.gaussian_filter(rng.random(walls.shape), 3)
    unknown = noise < np.quantile(noise, p_unknown)
    obs = np.where(walls, OCCUPIED, FREE).astype(np.float32)
    obs[unknown] = UNKNOWN
    return obs


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def kth_dir(tmp_path):
    """A data folder that names every KTH map of the split (empty map files): what
    :func:`mapexrl.pipeline.stage_paths` takes for the KTH data, without the real maps."""
    root = tmp_path / "kth_names"
    for map_id in maps.split_ids("all"):
        (root / map_id).mkdir(parents=True)
        for f in maps.REQUIRED_FILES:
            (root / map_id / f).touch()
    return root


@pytest.fixture(scope="session")
def small_map():
    """A small generated floor plan (13 x 40 m), no KTH data needed."""
    from mapexrl.generator import generate_floor_plan
    from mapexrl.maps import map_from_raw
    plan = generate_floor_plan(7, height_m=13.0, width_m=40.0, exterior_doors=0)
    return map_from_raw(plan.map_id, plan.occ_map, plan.valid_space)


def corridor_map():
    """A 2 m x 60 m corridor with a room above it behind a door near the left end.

    Returns (Map, start): the robot starts in the corridor 10 m from the left end.
    """
    from mapexrl.maps import Map
    H, W = 60, 600
    walls = np.zeros((H, W), bool)
    walls[[0, H - 1], :] = True
    walls[:, [0, W - 1]] = True
    walls[38, :] = True          # top wall of the corridor (rows 39..57)
    walls[38, 128:142] = False   # a 1.4 m door into the room above (rows 1..37)
    walls[1:38, 200] = True      # the room ends at column 200
    valid = np.zeros((H, W), np.uint8)
    valid[39:59, 1:W - 1] = 1
    valid[1:38, 1:200] = 2
    valid[1:38, 201:W - 1] = 3
    return Map("corridor", walls, valid, walls | (valid > 0)), (48, 100)


def leaky_map():
    """Two rooms (4 m x 4.4 m each, a non-room doorway between them) whose outer wall has a
    1.2 m opening to free space outside the building, as on 50037764_PLAN1.

    Returns (Map, start, opening): the robot starts in the left room; ``opening`` is the slice
    of columns of the gap in the bottom wall (row 50).
    """
    from mapexrl.maps import Map
    H, W = 70, 120
    walls = np.zeros((H, W), bool)
    walls[[10, 50], 10:101] = True
    walls[10:51, [10, 100]] = True
    walls[10:51, 55] = True
    walls[28:34, 55] = False     # doorway between the rooms (labelled 0, inside the building)
    opening = slice(25, 37)
    walls[50, opening] = False   # the leak: an opening in the outer wall
    valid = np.zeros((H, W), np.uint8)
    valid[11:50, 11:55] = 1
    valid[11:50, 56:100] = 2
    return Map("leaky", walls, valid, walls | (valid > 0)), (30, 30), opening


def informative_double(m):
    """``fixed_test_double`` with a mean that carries the same smooth field (0 to 0.45: no
    predicted wall, no beam stopped), so that the default prediction score (the total predictive
    variance p(1 - p), which is 0 where the mean is 0) has something to rank too."""
    from mapexrl.predictors import FixedPredictor, fixed_test_double
    d = fixed_test_double(m)
    return FixedPredictor(d.variance / max(float(d.variance.max()), 1e-12) * 0.45, d.variance)
