"""The fixed slot rules of tools/diagnostic_planners.py (used by results/diagnostics/)."""
import numpy as np

from mapexrl.maps import sample_starts
from mapexrl.observation import decision_slots
from mapexrl.planners import make_planner, run_episode
from mapexrl.predictors import fixed_test_double
from mapexrl.simulator import Simulator

RULES = "tools.diagnostic_planners:"


def test_rules_pick_from_their_slot_sets(small_map):
    sim = Simulator(small_map, fixed_test_double(small_map))
    picks = {}

    def check(s, d):
        u = np.where(d.candidate, d.utility, -np.inf)
        p = np.where(d.candidate, d.prediction, -np.inf)
        utility_slots = decision_slots(d, use_prediction=False)
        picks.setdefault("n", 0)
        picks["n"] += 1
        assert make_planner(RULES + "UtilityGreedy").choose(d) == int(np.argmax(u))
        assert make_planner(RULES + "PredictionGreedy").choose(d) == int(np.argmax(p))
        r = make_planner(RULES + "RandomUtilityTopN")
        r.reset(picks["n"])
        assert r.choose(d) in set(utility_slots.index[utility_slots.valid].tolist())

    run_episode(sim, make_planner(RULES + "UtilityGreedy"), sample_starts(small_map, 1, seed=0)[0],
                on_decision=check)
    assert picks["n"] >= 2


def test_random_rule_is_seeded(small_map):
    start = sample_starts(small_map, 1, seed=2)[0]
    runs = []
    for seed in (3, 3, 4):
        sim = Simulator(small_map, fixed_test_double(small_map))
        run_episode(sim, make_planner(RULES + "RandomUtilityTopN"), start, seed=seed)
        runs.append(np.array(sim.log.trajectory))
    assert np.array_equal(runs[0], runs[1])
