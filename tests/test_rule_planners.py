"""The rule planners utility_greedy, prediction_greedy and random_utility_top_n (Table II rows)."""
import numpy as np

from mapexrl.maps import sample_starts
from mapexrl.observation import decision_slots
from mapexrl.planners import run_episode
from mapexrl.predictors import fixed_test_double
from mapexrl.registry import make_planner
from mapexrl.simulator import Simulator


def test_rules_pick_from_their_slot_sets(small_map):
    sim = Simulator(small_map, fixed_test_double(small_map))
    picks = {"n": 0, "differ": 0}

    def check(s, d):
        u = np.where(d.candidate, d.utility, -np.inf)
        p = np.where(d.candidate, d.prediction, -np.inf)
        utility_slots = decision_slots(d, use_prediction=False)
        picks["n"] += 1
        assert make_planner("utility_greedy").choose(d) == int(np.argmax(u))
        assert make_planner("prediction_greedy").choose(d) == int(np.argmax(p))
        picks["differ"] += int(np.argmax(u)) != int(np.argmax(p))
        r = make_planner("random_utility_top_n")
        r.reset(picks["n"])
        k = r.choose(d)
        assert k in set(utility_slots.index[utility_slots.valid].tolist()) and d.candidate[k]

    run_episode(sim, make_planner("utility_greedy"), sample_starts(small_map, 1, seed=0)[0],
                on_decision=check)
    assert picks["n"] >= 2


def test_random_rule_is_seeded(small_map):
    start = sample_starts(small_map, 1, seed=2)[0]
    runs = []
    for seed in (3, 3, 4):
        sim = Simulator(small_map, fixed_test_double(small_map))
        run_episode(sim, make_planner("random_utility_top_n"), start, seed=seed)
        runs.append(np.array(sim.log.trajectory))
    assert np.array_equal(runs[0], runs[1])
