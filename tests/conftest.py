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
