import dataclasses

import numpy as np
import pytest

from mapexrl.config import Config, EpisodeConfig, LidarConfig
from mapexrl.maps import Map, sample_starts
from mapexrl.planners import MapExPlanner, NearestFrontier, RandomFrontier, run_episode
from mapexrl.predictors import FixedPredictor, ObservedOnlyPredictor, fixed_test_double
from mapexrl.simulator import (END_BUDGET, END_IOU, END_NO_FRONTIER, DRIVE_REACHED, Simulator)
from tests.conftest import corridor_map


def test_same_seed_same_episode_bit_for_bit(small_map):
    start = sample_starts(small_map, 1, seed=0)[0]
    runs = []
    for _ in range(2):
        sim = Simulator(small_map, fixed_test_double(small_map))
        summary = run_episode(sim, RandomFrontier(), start, seed=5)
        runs.append((summary, np.array(sim.log.trajectory), sim.observed.copy(),
                     np.array(sim.log.iou_curve)))
    (s1, t1, o1, c1), (s2, t2, o2, c2) = runs
    assert np.array_equal(t1, t2) and np.array_equal(o1, o2) and np.array_equal(c1, c2)
    assert {k: v for k, v in s1.items() if k != "wall_time_s"} == \
           {k: v for k, v in s2.items() if k != "wall_time_s"}
    # a different planner seed gives a different episode
    sim = Simulator(small_map, fixed_test_double(small_map))
    run_episode(sim, RandomFrontier(), start, seed=6)
    assert not np.array_equal(np.array(sim.log.trajectory), t1)


def test_budget_termination(small_map):
    cfg = Config(episode=EpisodeConfig(budget_steps=25))
    sim = Simulator(small_map, ObservedOnlyPredictor(), cfg)
    s = run_episode(sim, NearestFrontier(), sample_starts(small_map, 1, seed=1)[0])
    assert s["end_reason"] == END_BUDGET and s["steps"] == 25 and s["remaining_budget"] == 0
    assert s["reward"] == pytest.approx(max(0, s["final_iou"] - 0.4) * 1000)
    assert s["reward_user_study"] == pytest.approx(s["final_iou"] * 1000)
    # each step moves at most 6 cells (0.6 m straight, 0.85 m diagonal)
    t = np.array(sim.log.trajectory)
    assert len(t) == 26 and np.abs(np.diff(t, axis=0)).max() <= 6
    assert s["distance_m"] <= 25 * 6 * np.sqrt(2) * 0.1


def test_iou_termination_with_oracle(small_map):
    sim = Simulator(small_map, FixedPredictor.oracle(small_map.ground_truth))
    s = run_episode(sim, NearestFrontier(), sample_starts(small_map, 1, seed=2)[0])
    assert s["end_reason"] == END_IOU and s["final_iou"] >= 0.95
    assert s["steps"] == 0 and s["reward"] == pytest.approx((s["final_iou"] - 0.4) * 1000 + 500)


def test_no_frontier_termination():
    walls = np.zeros((40, 80), bool)
    walls[[5, 30], 5:31] = True
    walls[5:31, [5, 30]] = True  # a closed 2.4 m room: one scan sees all of it ...
    walls[[5, 30], 45:71] = True
    walls[5:31, [45, 70]] = True  # ... and a second one it can never see
    valid = np.zeros_like(walls, np.uint8)
    valid[6:30, 6:30] = 1
    valid[6:30, 46:70] = 2
    m = Map("boxes", walls, valid, walls | (valid > 0))
    sim = Simulator(m, ObservedOnlyPredictor())
    s = run_episode(sim, NearestFrontier(), (18, 18))
    assert s["end_reason"] == END_NO_FRONTIER and s["steps"] == 0
    assert s["final_iou"] == pytest.approx(0.5, abs=0.01)  # half of the walls seen
    assert s["reward"] == pytest.approx((s["final_iou"] - 0.4) * 1000 + 500)


def test_goal_reached_within_tolerance(small_map):
    sim = Simulator(small_map, ObservedOnlyPredictor())
    sim.reset(sample_starts(small_map, 1, seed=3)[0])
    d = sim.decide()
    k = NearestFrontier().choose(d)
    assert sim.drive(d, k) == DRIVE_REACHED
    target = d.centres[k]
    assert np.hypot(*(np.array(sim.pose) - target)) * 0.1 <= 1.0 + 1e-9 or \
        tuple(sim.pose) == tuple(d.approach[k])


def test_corridor_nearest_vs_mapex():
    m, start = corridor_map()
    cfg = Config(lidar=LidarConfig(range_m=8.0))
    # variance only far down the corridor: MapEx goes there, Nearest to the door next to it
    var = np.zeros(m.shape, np.float32)
    var[39:59, 170:] = 0.25
    predictor = FixedPredictor(np.zeros(m.shape, np.float32), var)
    sim = Simulator(m, predictor, cfg)
    sim.reset(start)
    d = sim.decide()
    assert d.candidate.sum() >= 2
    near, far = NearestFrontier().choose(d), MapExPlanner().choose(d)
    assert near != far
    assert d.centres[near][0] < 39  # in the room above, through the door
    assert d.centres[far][1] >= 170 and d.centres[far][0] >= 39  # at the corridor's far end
    assert d.visible_variance[far] > 0 and d.euclidean_m[near] < d.euclidean_m[far]


def test_decision_scores_are_normalised(small_map):
    sim = Simulator(small_map, fixed_test_double(small_map))
    sim.reset(sample_starts(small_map, 1, seed=4)[0])
    d = sim.decide()
    c = d.candidate
    for s in (d.utility, d.prediction):
        assert s[c].max() == pytest.approx(1.0) and s[c].min() >= 0 and (s[~c] == 0).all()
    # path lengths come from one distance field and match A*
    from mapexrl.planning import astar
    k = int(np.flatnonzero(c)[0])
    p = astar(d.cost, d.pose, d.approach[k])
    assert d.path_m[k] == pytest.approx(p.length_cells * 0.1)
    t = d.top_n
    assert t.valid.sum() == min(10, c.sum()) or t.valid.sum() < c.sum()
    assert all(c[i] for i in t.index[t.valid])


def test_start_in_wall_is_an_error(small_map):
    sim = Simulator(small_map, ObservedOnlyPredictor())
    r, c = np.argwhere(small_map.ground_truth)[0]
    with pytest.raises(ValueError, match="inside a wall"):
        sim.reset((r, c))


@pytest.mark.parametrize("planner", [NearestFrontier, RandomFrontier])
def test_robot_stays_in_the_building(planner):
    """On a map whose outer wall has an opening the robot drives out when the exterior is
    drivable (the old behaviour); by default no pose and no goal lies outside, while the LiDAR
    still sees out through the opening."""
    from tests.conftest import leaky_map
    m, start, opening = leaky_map()
    ext = m.exterior
    cfg = Config(episode=EpisodeConfig(budget_steps=120, iou_stop=1.01))  # explore to the end
    leak = dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, exterior_drivable=True))
    runs = {}
    for name, c in (("leak", leak), ("stay", cfg)):
        sim = Simulator(m, ObservedOnlyPredictor(), c)
        run_episode(sim, planner(), start, seed=3)
        poses = np.array(sim.log.trajectory)
        goals = np.array(sim.log.goals).reshape(-1, 3)[:, 1:]
        runs[name] = (ext[poses[:, 0], poses[:, 1]].any(), ext[goals[:, 0], goals[:, 1]].any(),
                      sim.observed, poses)
    assert runs["leak"][0] and runs["leak"][1]
    out_pose, out_goal, observed, poses = runs["stay"]
    assert not out_pose and not out_goal
    assert (observed[ext] == 0).sum() > 100          # the outside is seen ...
    assert (poses[:, 1] > 55).any()                  # ... and the other room explored


def test_prediction_score_sums_the_configured_uncertainty():
    """Default: the total predictive variance p(1 - p) of the mean; "variance": the variance
    across the members (the paper's score). MapEx's score sums the latter either way."""
    m, start = corridor_map()
    var = np.zeros(m.shape, np.float32)
    var[39:59, 170:] = 0.25                       # variance only far down the corridor
    mean = np.full(m.shape, 0.3, np.float32)      # p(1 - p) = 0.21 on every unknown cell
    decisions = {}
    for unc in ("total", "variance"):
        cfg = Config(lidar=LidarConfig(range_m=8.0))
        cfg = dataclasses.replace(cfg, scoring=dataclasses.replace(cfg.scoring,
                                                                   prediction_uncertainty=unc))
        sim = Simulator(m, FixedPredictor(mean, var), cfg)
        sim.reset(start)
        decisions[unc] = sim.decide()
    t, v = decisions["total"], decisions["variance"]
    c = t.candidate
    assert not np.allclose(t.visible_total_variance[c], t.visible_variance[c])
    assert np.array_equal(t.visible_uncertainty, t.visible_total_variance)
    assert np.array_equal(v.visible_uncertainty, v.visible_variance)
    assert np.array_equal(t.mapex_score, v.mapex_score)
    assert not np.allclose(t.prediction[c], v.prediction[c])
    assert np.allclose(t.prediction[c], t._normalised(t.visible_total_variance, t.path_m)[c])
