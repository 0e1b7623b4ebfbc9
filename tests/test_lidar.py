import numpy as np
import pytest

from mapexrl import reference
from mapexrl.config import LidarConfig
from mapexrl.grid import FREE, OCCUPIED, UNKNOWN, new_observed_map
from mapexrl.lidar import Lidar
from tests.conftest import random_walls


def small_lidar(shape, n_beams=360, range_m=3.0):
    return Lidar(shape, LidarConfig(n_beams=n_beams, range_m=range_m))


def compare(walls, pose, lidar, observed=None):
    obs = new_observed_map(walls.shape) if observed is None else observed
    ref_obs = obs.copy()
    res = lidar.scan(walls, obs, pose)
    free, hit, n_new = reference.lidar_scan(walls, ref_obs, pose, lidar.dr, lidar.dc, lidar.steps)
    assert np.array_equal(obs, ref_obs)
    assert {tuple(x) for x in res.free_cells()} == free
    assert {tuple(x) for x in res.hit_cells()} == hit
    assert len(res.free) == len(free) and len(res.hit) == len(hit)  # unique
    assert res.n_new == n_new
    return obs, res


@pytest.mark.parametrize("seed", range(8))
def test_matches_reference_on_random_maps(seed):
    rng = np.random.default_rng(seed)
    walls = random_walls(rng, (40, 50), density=0.05 + 0.02 * seed)
    lidar = small_lidar(walls.shape, n_beams=int(rng.integers(50, 800)), range_m=float(rng.uniform(0.5, 4)))
    obs = new_observed_map(walls.shape)
    for _ in range(5):  # successive scans accumulate into one map
        free = np.argwhere(~walls)
        pose = free[rng.integers(len(free))]
        obs, _ = compare(walls, pose, lidar, obs)


def test_full_size_scan_on_room():
    walls = np.zeros((300, 300), bool)
    walls[[20, 279], 20:280] = True
    walls[20:280, [20, 279]] = True
    lidar = Lidar(walls.shape)  # 2500 beams, 20 m
    obs, res = compare(walls, (150, 150), lidar)
    # a 25.8 m room fits the 20 m range from its centre: every wall of it is seen
    assert obs[21:279, 21:279].max() == FREE
    assert (obs[walls] == OCCUPIED).mean() > 0.95
    assert (obs[:20, :] == UNKNOWN).all()


def test_beam_along_border_and_corner():
    walls = np.zeros((10, 30), bool)
    lidar = small_lidar(walls.shape, n_beams=4, range_m=2.5)  # beams 0, 90, 180, 270 degrees
    obs, res = compare(walls, (0, 0), lidar)
    # the beam along row 0 sees 25 cells, the one along col 0 too; the others leave the map
    assert (obs[0, :26] == FREE).all() and obs[0, 26] == UNKNOWN
    assert (obs[:10, 0] == FREE).all()
    assert len(res.hit) == 0  # the border is not a wall


def test_robot_next_to_wall():
    walls = np.zeros((20, 20), bool)
    walls[:, 11] = True
    lidar = small_lidar(walls.shape, n_beams=720, range_m=1.5)
    obs, res = compare(walls, (10, 10), lidar)
    assert obs[10, 11] == OCCUPIED
    assert (obs[:, 12:] == UNKNOWN).all()  # nothing seen through the wall


def test_diagonal_wall_is_not_see_through():
    walls = np.zeros((30, 30), bool)
    for i in range(30):
        walls[i, 29 - i] = True  # anti-diagonal wall of single cells touching at corners
    lidar = small_lidar(walls.shape, n_beams=1440, range_m=4.0)
    obs, _ = compare(walls, (5, 5), lidar)
    behind = np.add.outer(np.arange(30), np.arange(30)) > 29
    assert (obs[behind] == UNKNOWN).all()
    assert (obs[walls] != FREE).all()


def test_occupied_never_reverts():
    walls = np.zeros((20, 20), bool)
    obs = new_observed_map(walls.shape)
    obs[10, 12] = OCCUPIED  # pretend an earlier scan marked it
    lidar = small_lidar(walls.shape, n_beams=720, range_m=1.5)
    lidar.scan(walls, obs, (10, 10))
    assert obs[10, 12] == OCCUPIED


def test_deterministic_run_to_run():
    rng = np.random.default_rng(0)
    walls = random_walls(rng, (60, 60))
    lidar = Lidar(walls.shape)
    a, b = new_observed_map(walls.shape), new_observed_map(walls.shape)
    free = np.argwhere(~walls)
    for p in free[::97]:
        ra = lidar.scan(walls, a, p)
        rb = lidar.scan(walls, b, p)
        assert np.array_equal(ra.free, rb.free) and np.array_equal(ra.hit, rb.hit)
    assert np.array_equal(a, b)


def test_bad_pose_is_a_clear_error():
    walls = np.zeros((10, 10), bool)
    walls[3, 3] = True
    lidar = small_lidar(walls.shape)
    obs = new_observed_map(walls.shape)
    with pytest.raises(ValueError, match="outside the map"):
        lidar.scan(walls, obs, (10, 0))
    with pytest.raises(ValueError, match="inside a wall"):
        lidar.scan(walls, obs, (3, 3))
    with pytest.raises(ValueError, match="float32"):
        lidar.scan(walls, obs.astype(np.float64), (0, 0))
