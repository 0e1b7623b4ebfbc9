"""benchmarks.wall_rule_reward: one run with the stop off gives each wall rule's episode."""
import pytest

from benchmarks.wall_rule_reward import rule_episode, rule_outcomes, tables
from mapexrl.config import Config, EpisodeConfig
from mapexrl.planners import NearestFrontier, UtilityGreedy, run_episode
from mapexrl.predictors import ObservedOnlyPredictor
from mapexrl.simulator import Simulator
from mapexrl.starts import sample_starts
from mapexrl.walls import predicted_walls


def test_outcome_is_the_first_point_at_the_stop_else_the_end():
    ep = EpisodeConfig()
    points = [(500.0, {"a": 0.50, "b": 0.60}), (400.0, {"a": 0.96, "b": 0.70}),
              (300.0, {"a": 0.97, "b": 0.80})]
    out = rule_outcomes(points, 0.95, ep)
    assert out["a"] == pytest.approx(((0.96 - 0.4) * 1000 + 400, 0.96, 400.0, 1))
    assert out["b"] == pytest.approx(((0.80 - 0.4) * 1000 + 300, 0.80, 300.0, 2))


def test_the_replayed_rule_is_the_real_episode(small_map):
    """The predictor's own rule, replayed, gives the reward of the episode with the stop on;
    with a rule whose IoU differs, the replay ends elsewhere."""
    cfg = Config(episode=EpisodeConfig(budget_steps=200))
    ended_early = 0
    for planner in (NearestFrontier, UtilityGreedy):
        for start in sample_starts(small_map, 2, seed=4):
            p = ObservedOnlyPredictor()
            own = lambda mu, p=p: predicted_walls(mu, p.wall_threshold, p.wall_rule)
            table = {"own": own, "none": lambda mu: predicted_walls(mu, 0.999)}
            out, n = rule_episode(small_map, p, planner(), start, 3, table, cfg)
            sim = Simulator(small_map, ObservedOnlyPredictor(), cfg)
            real = run_episode(sim, planner(), start, seed=3)
            assert out["own"][0] == pytest.approx(real["reward"], abs=1e-9)
            assert out["own"][1] == pytest.approx(real["final_iou"], abs=1e-12)
            ended_early += real["end_reason"] == "iou" and out["own"][3] < n - 1
    assert ended_early  # at least one episode stopped by the IoU before the stopless run ended


def test_tables_pair_against_the_reference():
    import pandas as pd
    rows = [{"method": "m", "map": "x", "start_index": i, "rule": r, "reward": v + i}
            for i in range(3) for r, v in (("ridge 0.15", 100.0), ("other", 110.0))]
    t, p = tables(pd.DataFrame(rows))
    assert t.index[0] == "other" and p.loc["other"].paired_mean == pytest.approx(10.0)
    assert p.loc["other"].wins == 3 and p.loc["ridge 0.15"].paired_mean == 0
