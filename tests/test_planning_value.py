"""The planning-value benchmark's pieces: wrong cells, realised gain, per-decision Spearman,
top-1 ratio, the paired bootstrap CI, and the whole protocol on a small generated map."""
import math

import numpy as np
import pytest
from scipy import ndimage, stats

from mapexrl import planning_value as pv
from mapexrl import reference
from mapexrl.config import Config, EpisodeConfig
from mapexrl.grid import OCCUPIED, UNKNOWN
from mapexrl.lidar import Lidar
from mapexrl.maps import sample_starts
from mapexrl.metrics import IoUMetric
from mapexrl.walls import predicted_walls
from mapexrl.planners import NearestFrontier
from mapexrl.predictors import FixedPredictor, ObservedOnlyPredictor, fixed_test_double
from mapexrl.simulator import Simulator


def _decision_after(m, predictor, start, n_drives=2):
    """A decision of a Nearest episode after ``n_drives`` drives (some of the map unknown)."""
    sim = Simulator(m, predictor, Config(episode=EpisodeConfig(iou_stop=1.01)))
    sim.reset(start)
    d = sim.decide()
    for _ in range(n_drives):
        sim.drive(d, NearestFrontier().choose(d))
        d = sim.decide()
    assert d is not None and d.candidate.sum() >= 2
    return sim, d


def test_wrong_cells_are_the_metrics_fp_and_fn(small_map, rng):
    sim, d = _decision_after(small_map, fixed_test_double(small_map), sample_starts(small_map, 1, seed=4)[0])
    metric = IoUMetric(small_map.ground_truth, small_map.valid_space)
    for mean in (d.mean, rng.random(d.mean.shape).astype(np.float32)):
        wrong = pv.wrong_cells(mean, d.observed, metric)
        res = metric.counts(mean, d.observed)
        assert wrong.sum() == res.fp + res.fn
        _, tp, fp, fn = reference.iou(mean >= 0.5, d.observed, small_map.ground_truth,
                                      small_map.valid_space)
        assert (fp, fn) == (res.fp, res.fn)
    oracle = small_map.ground_truth.astype(np.float32)
    assert not pv.wrong_cells(oracle, d.observed, metric).any()
    # under the ridge rule too: the metric's FP + FN, from the reference on the ridge's walls
    ridge = IoUMetric(small_map.ground_truth, small_map.valid_space, wall_threshold=0.3,
                      wall_rule="ridge")
    mean = rng.random(d.mean.shape).astype(np.float32)
    res = ridge.counts(mean, d.observed)
    assert pv.wrong_cells(mean, d.observed, ridge).sum() == res.fp + res.fn
    _, _, fp, fn = reference.iou(predicted_walls(mean, 0.3, "ridge"), d.observed,
                                 small_map.ground_truth, small_map.valid_space)
    assert (fp, fn) == (res.fp, res.fn) and (fp, fn) != tuple(
        reference.iou(mean >= 0.3, d.observed, small_map.ground_truth, small_map.valid_space)[2:])


def test_realised_gain_against_a_slow_scan(small_map):
    m = small_map
    sim, d = _decision_after(m, ObservedOnlyPredictor(), sample_starts(m, 1, seed=4)[0])
    lidar = Lidar(m.shape)
    wrong = pv.wrong_cells(d.mean, d.observed, sim.metric)
    gain = pv.realised_gain(d, lidar, m.ground_truth, wrong)
    assert np.isnan(gain[~d.candidate]).all() and (gain[d.candidate] >= 0).all()
    # slow: the reference scan on a copy of the observed map, the metric's FP / FN by SciPy
    se = np.ones((5, 5), bool)
    p_m = np.where(d.observed == UNKNOWN, d.mean >= 0.5, d.observed == OCCUPIED)
    g = m.ground_truth
    slow_wrong = (g & ~ndimage.binary_dilation(p_m, se)) | (
        ~g & p_m & m.rooms & ~ndimage.binary_dilation(g, se))
    assert np.array_equal(wrong, slow_wrong)
    for k in np.flatnonzero(d.candidate):
        obs = d.observed.copy()
        reference.lidar_scan(g, obs, d.approach[k], lidar.dr, lidar.dc, lidar.steps)
        new = (obs != UNKNOWN) & (d.observed == UNKNOWN)
        want = (new & slow_wrong).sum() / max(d.path_m[k], 0.1)
        assert gain[k] == pytest.approx(want, rel=1e-12)
    # the observed-only prediction misses every unseen wall: visiting frontiers shows some
    assert gain[d.candidate].max() > 0
    # an approach cell that is an unknown true wall: the scan is made from the centre
    k = int(np.flatnonzero(d.candidate)[0])
    from_centre = d.approach.copy()
    from_centre[k] = d.centres[k]
    d.approach = from_centre
    want = pv.realised_gain(d, lidar, g, wrong)[k]
    walls = np.argwhere(g & (d.observed == UNKNOWN))
    d.approach = from_centre.copy()
    d.approach[k] = walls[0]
    assert pv.realised_gain(d, lidar, g, wrong)[k] == want
    # a prediction with nothing wrong has nothing to gain
    none_wrong = np.zeros(m.shape, bool)
    assert (pv.realised_gain(d, lidar, g, none_wrong)[d.candidate] == 0).all()


def test_spearman_per_decision(rng):
    gain = np.array([0.0, 1.0, 5.0, 2.0])
    assert pv.spearman(gain * 3 + 1, gain) == pytest.approx(1.0)
    assert pv.spearman(-gain, gain) == pytest.approx(-1.0)
    assert pv.spearman(np.ones(4), gain) == 0.0           # a constant score ranks nothing
    assert math.isnan(pv.spearman(gain, np.ones(4)))     # nothing to rank
    assert math.isnan(pv.spearman([1.0], [2.0]))
    for _ in range(5):                                    # ties included, against SciPy
        a = rng.integers(0, 4, 12).astype(float)
        b = rng.integers(0, 5, 12).astype(float)
        assert pv.spearman(a, b) == pytest.approx(stats.spearmanr(a, b).statistic)


def test_top1_ratio():
    gain = np.array([1.0, 4.0, 2.0])
    assert pv.top1_ratio(np.array([0.1, 0.9, 0.5]), gain) == 1.0
    assert pv.top1_ratio(np.array([0.9, 0.1, 0.5]), gain) == 0.25
    assert pv.top1_ratio(np.array([0.5, 0.1, 0.5]), gain) == 0.25  # ties: the first
    assert math.isnan(pv.top1_ratio(np.array([1.0, 2.0]), np.zeros(2)))


def test_paired_bootstrap_ci(rng):
    a = rng.normal(0.5, 0.2, 400)
    lo, hi = pv.paired_bootstrap_ci(a, a - 0.1, n=2000)
    assert lo == pytest.approx(0.1) and hi == pytest.approx(0.1)  # constant difference
    b = a - rng.normal(0.05, 0.3, 400)
    lo, hi = pv.paired_bootstrap_ci(a, b, n=4000, seed=1)
    d = a - b
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))               # the normal approximation
    assert lo < d.mean() < hi
    assert lo == pytest.approx(d.mean() - half, abs=0.25 * half)
    assert hi == pytest.approx(d.mean() + half, abs=0.25 * half)
    assert pv.paired_bootstrap_ci(a, b, n=4000, seed=1) == (lo, hi)  # seeded
    assert all(math.isnan(x) for x in pv.paired_bootstrap_ci([], []))


def test_figures_from_hand_made_samples():
    gain = np.array([0.0, 1.0, 2.0, 3.0])

    def sample(pred, util, visited, truth, p):
        return pv.DecisionSample("m", 0, 0, gain, np.asarray(util, float),
                                 {("per_cell", "total"): np.asarray(pred, float)},
                                 {"per_cell": np.stack([visited, np.asarray(visited) // 5], 1)},
                                 np.stack([truth, np.asarray(truth) // 10], 1), p)

    samples = [sample([0, 1, 2, 3], [3, 2, 1, 0], [10, 10, 10, 10], [10, 20, 40, 10], 0.2),
               sample([0, 1, 3, 2], [0, 1, 2, 3], [5, 5, 5, 5], [10, 10, 10, 10], 0.4)]
    f = pv.figures(samples, "per_cell", pv.PlanningValueConfig(n_bootstrap=500))
    assert f["frontier_rank_rho_prediction"] == pytest.approx((1.0 + 0.8) / 2)
    assert f["frontier_rank_rho_utility"] == pytest.approx(0.0)
    assert f["frontier_rank_top1_prediction"] == pytest.approx((1.0 + 2 / 3) / 2)
    assert f["prediction_visible_ratio"] == pytest.approx(0.5)  # median of 1, .5, .25, 1, .5 x4
    # unknown cells: 2/1, 2/2, 2/4, 2/1 and 1/1 x4 -> median 1
    assert f["prediction_visible_unknown_ratio"] == pytest.approx(1.0)
    assert f["predictor_free_unknown_mean_p"] == pytest.approx(0.3)
    assert f["frontier_rank_decisions"] == 2
    # gaps 2.0 and -0.2: a resample of two draws is both -0.2 with probability 1/4 > 2.5 %
    assert f["frontier_rank_rho_gap_ci_low"] == pytest.approx(-0.2)


def test_protocol_on_a_small_map(small_map):
    m = small_map
    starts = {m.map_id: sample_starts(m, 2, seed=11)}
    cfg = pv.PlanningValueConfig(n_bootstrap=200)
    predictor = fixed_test_double(m)
    samples = pv.collect(predictor, [m], starts, pv=cfg, progress=False)
    assert samples
    for s in samples:
        assert s.decision % 3 == 0 and len(s.gain) >= 4
        assert set(s.prediction) == {(r, u) for r in ("per_cell", "accumulate")
                                     for u in ("total", "variance")}
        # the per-cell beam never stops earlier than the accumulating one
        assert (s.visited["per_cell"] >= s.visited["accumulate"]).all()
        assert (s.truly_visible[:, 0] >= 1).all() and (s.truly_visible[:, 0] >= s.truly_visible[:, 1]).all()
    for i in (0, 1):
        assert sum(s.start_index == i for s in samples) <= 8
    # a name, a factory and an instance give the same figures
    by_instance = {(r, u): pv.figures(samples, r, cfg, u) for r in cfg.stop_rules
                   for u in cfg.uncertainties}
    by_factory = pv.collect(fixed_test_double, [m], starts, pv=cfg, progress=False)
    assert {(r, u): pv.figures(by_factory, r, cfg, u) for r in cfg.stop_rules
            for u in cfg.uncertainties} == by_instance
    # the two uncertainties are different scores of the same decisions
    assert any(not np.array_equal(s.prediction["per_cell", "total"], s.prediction["per_cell", "variance"])
               for s in samples)
    f = by_instance["per_cell", "total"]
    assert -1 <= f["frontier_rank_rho_prediction"] <= 1 and -1 <= f["frontier_rank_rho_utility"] <= 1
    assert 0 <= f["frontier_rank_top1_prediction"] <= 1 and f["prediction_visible_ratio"] > 0
    # the oracle predicts nothing wrong, so no decision has a gain to rank
    oracle = pv.collect(FixedPredictor.oracle(m.ground_truth), [m], starts,
                        Config(episode=EpisodeConfig(iou_stop=1.01)), cfg, progress=False)
    assert oracle and all((s.gain == 0).all() for s in oracle)
    assert math.isnan(pv.figures(oracle, "per_cell", cfg)["frontier_rank_rho_prediction"])


def test_lookahead_scores_ride_along_on_the_same_decisions(small_map):
    from mapexrl.lookahead import ImaginedSimulator, imagined_walls, lookahead_scores
    m = small_map
    starts = {m.map_id: sample_starts(m, 1, seed=11)}
    plain = pv.PlanningValueConfig(n_bootstrap=200, max_decisions=3)
    cfg = pv.PlanningValueConfig(n_bootstrap=200, max_decisions=3, lookahead_horizon=1)
    predictor = fixed_test_double(m)
    without = pv.collect(predictor, [m], starts, pv=plain, progress=False)
    samples = pv.collect(predictor, [m], starts, pv=cfg, progress=False)
    assert len(samples) == len(without) > 0 and not without[0].lookahead
    for a, b in zip(samples, without):   # the episodes are the same
        np.testing.assert_array_equal(a.gain, b.gain)
        assert set(a.lookahead) == {"predicted", "optimistic"}
        assert all(len(v) == len(a.gain) and (v >= 0).all() for v in a.lookahead.values())
    # the first sample's optimistic scores by hand
    sim = Simulator(m, predictor)
    sim.reset(tuple(starts[m.map_id][0]))
    d = sim.decide()
    while sim.decisions - 1 < samples[0].decision:   # the Nearest episode up to that decision
        sim.drive(d, NearestFrontier().choose(d))
        d = sim.decide()
    d.path_m   # as in the benchmark: drives follow the distance field's paths (not A*'s)
    isim = ImaginedSimulator(sim)
    isim.imagine(imagined_walls(sim, d, "optimistic"))
    np.testing.assert_allclose(samples[0].lookahead["optimistic"],
                               lookahead_scores(isim, d, np.flatnonzero(d.candidate), 1)[:, 0])
    figs = pv.lookahead_figures(samples, cfg)
    assert set(figs) == {"frontier_rank_rho_lookahead_predicted", "frontier_rank_top1_lookahead_predicted",
                         "frontier_rank_rho_lookahead_optimistic", "frontier_rank_top1_lookahead_optimistic",
                         "frontier_rank_lookahead_gap_ci_low"}
    assert all(-1 <= v <= 1 for v in figs.values())
    assert pv.lookahead_figures(without, plain) == {}


def test_variant_suffixes():
    assert pv.variant_suffix("per_cell", "total") == ""
    assert pv.variant_suffix("per_cell", "variance") == "_variance"
    assert pv.variant_suffix("accumulate", "total") == "_accumulate"
    assert pv.variant_suffix("accumulate", "variance") == "_accumulate_variance"


def test_parse_maps_for_validation_sets():
    maps_ = pv.parse_maps("generated:71000-71001")
    assert [m.map_id for m in maps_] == ["gen_71000"]
    for bad in ("generated:5", "generated:9-3", "val"):
        with pytest.raises(SystemExit, match="--maps"):
            pv.parse_maps(bad)
