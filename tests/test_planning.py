import math

import numpy as np
import pytest

from mapexrl import reference
from mapexrl.config import PlanningConfig
from mapexrl.grid import FREE, OCCUPIED, UNKNOWN
from mapexrl.planning import (UNREACHABLE, astar, cost_map, distance_field, follow_path,
                              path_length)
from tests.conftest import random_observed, random_walls


@pytest.mark.parametrize("seed", range(8))
def test_cost_map_matches_reference(seed):
    rng = np.random.default_rng(seed)
    obs = random_observed(rng, random_walls(rng, (40, 60)), p_unknown=rng.uniform(0, 0.8))
    cfg = PlanningConfig(inflation_cells=int(rng.integers(0, 3)), max_cell_cost=int(rng.integers(2, 12)),
                         unknown_cost=int(rng.integers(1, 20)))
    got = cost_map(obs, cfg)
    want = reference.cost_map(obs, cfg.inflation_cells, cfg.max_cell_cost, cfg.unknown_cost)
    assert np.array_equal(got, want)


@pytest.mark.parametrize("seed", range(4))
def test_cost_map_keep_out_matches_reference(seed):
    rng = np.random.default_rng(50 + seed)
    obs = random_observed(rng, random_walls(rng, (40, 60)), p_unknown=0.4)
    keep_out = rng.random(obs.shape) < 0.2
    got = cost_map(obs, PlanningConfig(), keep_out)
    assert np.array_equal(got, reference.cost_map(obs, keep_out=keep_out))
    assert (got[keep_out] == 0).all() and (got[~keep_out] == cost_map(obs)[~keep_out]).all()


def test_cost_map_all_free_is_cheapest():
    obs = np.zeros((10, 10), np.float32)
    assert (cost_map(obs) == 1).all()


@pytest.mark.parametrize("seed", range(8))
def test_distance_field_matches_dijkstra_reference(seed):
    rng = np.random.default_rng(seed)
    walls = random_walls(rng, (35, 45))
    obs = random_observed(rng, walls, p_unknown=0.3)
    cost = cost_map(obs)
    free = np.argwhere(cost > 0)
    start = free[rng.integers(len(free))]
    field = distance_field(cost, start)
    want = reference.distance_field(cost, start)
    assert np.array_equal(field.cost.astype(np.int64), want)
    # every reachable cell's path is legal, costs what the field says, and is as long as it says
    for cell in np.argwhere(field.cost != UNREACHABLE)[::7]:
        path = field.path_to(cell)
        assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(cell)
        assert reference.path_cost(cost, path) == field.cost[tuple(cell)]
        assert math.isclose(path_length(path), field.length[tuple(cell)], rel_tol=1e-12)
        # A* finds the same optimal cost
        p = astar(cost, start, cell)
        assert p.cost == field.cost[tuple(cell)]
        assert reference.path_cost(cost, p.cells) == p.cost


def test_unreachable_goal():
    obs = np.zeros((20, 20), np.float32)
    obs[:, 10] = OCCUPIED
    cost = cost_map(obs)
    assert astar(cost, (5, 2), (5, 18)) is None
    field = distance_field(cost, (5, 2))
    assert field.cost[5, 18] == UNREACHABLE and field.path_to((5, 18)) is None
    assert not field.reachable(np.array([[5, 18]]))[0] and field.reachable(np.array([[5, 5]]))[0]
    assert np.isinf(field.path_lengths(np.array([[5, 18]]))[0])
    # a goal inside the inflated wall is unreachable too
    assert astar(cost, (5, 2), (5, 9)) is None


def test_no_corner_cutting_through_diagonal_gap():
    obs = np.zeros((9, 9), np.float32)
    cost = np.ones((9, 9), np.int32)
    cost[4, :4] = 0
    cost[:4, 4] = 0
    cost[3, 3] = 1  # the only opening is a diagonal squeeze at (3, 3)-(4, 4)
    cost[3, 4] = 0
    cost[4, 3] = 0
    p = astar(cost, (0, 0), (8, 8))
    assert p is None or all(not (abs(a[0] - b[0]) == 1 and abs(a[1] - b[1]) == 1
                                 and (cost[a[0], b[1]] == 0 or cost[b[0], a[1]] == 0))
                            for a, b in zip(p.cells[:-1], p.cells[1:]))
    assert astar(cost, (0, 0), (8, 8)) is None


def test_start_inside_inflation_can_leave():
    obs = np.zeros((10, 10), np.float32)
    obs[5, 6] = OCCUPIED
    cost = cost_map(obs)
    assert cost[5, 5] == 0
    p = astar(cost, (5, 5), (0, 0))
    assert p is not None and tuple(p.cells[0]) == (5, 5)
    assert distance_field(cost, (5, 5)).cost[0, 0] == p.cost


def test_straight_path_length():
    cost = np.ones((5, 20), np.int32)
    p = astar(cost, (2, 0), (2, 19))
    assert p.length_cells == 19 and p.cost == 19 * 5
    p = astar(cost, (0, 0), (4, 4))
    assert math.isclose(p.length_cells, 4 * math.sqrt(2)) and p.cost == 4 * 7


def test_follow_path():
    gt = np.zeros((3, 20), bool)
    path = np.stack([np.ones(20, int), np.arange(20)], axis=1)
    assert follow_path(path, 0, gt) == (6, False)
    assert follow_path(path, 16, gt) == (19, False)  # cut short at the goal
    gt[1, 9] = True
    assert follow_path(path, 6, gt) == (8, True)  # stops before the wall
    with pytest.raises(ValueError, match="not 8-neighbours"):
        follow_path(np.array([[0, 0], [0, 2]]), 0, gt)


def test_deterministic():
    rng = np.random.default_rng(3)
    cost = cost_map(random_observed(rng, random_walls(rng, (60, 60))))
    start = np.argwhere(cost > 0)[0]
    a, b = distance_field(cost, start), distance_field(cost, start)
    assert np.array_equal(a.cost, b.cost) and np.array_equal(a.parent, b.parent)
    assert np.array_equal(a.length, b.length)
