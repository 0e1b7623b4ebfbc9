"""The wall rules of ``mapexrl.walls`` and the calibration's ``--rule``."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from mapexrl.grid import new_observed_map
from mapexrl.metrics import IoUMetric
from mapexrl.predictors import FixedPredictor
from mapexrl.prediction import calibrate
from mapexrl.prediction.data import FACTOR, to_fine
from mapexrl.walls import (BLOCK, block_mean, check_rule, predicted_walls, ridge_blocks,
                           ridge_blocks_reference)


@pytest.mark.parametrize("seed", range(5))
def test_ridge_matches_the_slow_reference(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(rng.integers(1, 30, size=2))
    p = (rng.integers(0, 6, size=shape) / 5).astype(np.float32)   # coarse values: many ties
    assert np.array_equal(ridge_blocks(p), ridge_blocks_reference(p))


def test_block_mean_is_exact_on_blocks_and_averages_the_border():
    rng = np.random.default_rng(0)
    coarse = rng.random((7, 9)).astype(np.float32)
    fine = to_fine(coarse, (13, 17))                     # odd shape: cropped border blocks
    assert np.array_equal(block_mean(fine), coarse)
    a = np.arange(9, dtype=np.float32).reshape(3, 3)
    np.testing.assert_allclose(block_mean(a), [[2.0, 3.5], [6.5, 8.0]])


def test_threshold_rule_is_the_plain_cut():
    rng = np.random.default_rng(1)
    mean = rng.random((20, 31)).astype(np.float32)
    assert np.array_equal(predicted_walls(mean, 0.35), mean >= 0.35)
    assert np.array_equal(predicted_walls(mean, 0.35, "threshold"), mean >= 0.35)


def test_ridge_thins_a_blurred_wall_to_its_centre_line():
    """A vertical wall blurred across five blocks: the cut at 0.1 keeps five block columns, the
    ridge one, the centre; and the ridge is always inside the plain cut (block-constant mean)."""
    profile = np.array([0.0, 0.15, 0.4, 0.7, 0.4, 0.15, 0.0], np.float32)
    coarse = np.tile(profile, (12, 1))
    mean = to_fine(coarse, (24, 14))
    plain, ridge = predicted_walls(mean, 0.1), predicted_walls(mean, 0.1, "ridge")
    assert set(np.flatnonzero(plain.any(axis=0)) // FACTOR) == {1, 2, 3, 4, 5}
    assert set(np.flatnonzero(ridge.any(axis=0)) // FACTOR) == {3}
    assert ridge[:, 6:8].all() and not (ridge & ~plain).any()
    flat = np.full((8, 8), 0.6, np.float32)              # no ridge in a plateau
    assert not predicted_walls(flat, 0.1, "ridge").any() and predicted_walls(flat, 0.1).all()


def test_ridge_raises_the_tolerant_iou_of_a_blurred_prediction(small_map):
    """The reason for the rule: on a map whose walls the predictor has right but blurred, and
    surer of some than of others (the right half at a third of the left's height), a low cut of
    the ridge scores a higher IoU than any cut of the mean itself."""
    m = small_map
    obs = new_observed_map(m.shape)
    coarse = block_mean(m.ground_truth.astype(np.float32))
    blurred = ndimage.gaussian_filter(coarse, 1.5).astype(np.float32)
    blurred /= blurred.max()
    blurred[:, blurred.shape[1] // 2:] /= 3
    mean = to_fine(blurred, m.shape)
    metric = IoUMetric(m.ground_truth, m.valid_space)
    grid = np.round(np.arange(0.05, 0.96, 0.05), 2)
    best_plain = max(metric(predicted_walls(mean, t), obs) for t in grid)
    best_ridge = max(metric(predicted_walls(mean, t, "ridge"), obs) for t in grid)
    assert best_ridge > best_plain + 0.05


def test_sweep_takes_the_rule(small_map):
    """The calibration sweep scores the ridge rule: a predictor that is exact (walls at 0.4)
    loses nothing to its ridge at a cut below 0.4 and everything at a cut above."""
    pred = FixedPredictor(m_mean := small_map.ground_truth.astype(np.float32) * 0.4,
                          np.zeros_like(m_mean))
    df = calibrate.sweep([small_map], lambda m: pred, thresholds=(0.3, 0.45), n_starts=1,
                         levels=(0.2,), progress=False, rule="ridge")
    assert len(df) > 0 and set(df.threshold) == {0.3, 0.45}
    assert (df[df.threshold == 0.45].iou.values < df[df.threshold == 0.3].iou.values).all()


def test_bad_rules_and_inputs_are_named():
    with pytest.raises(ValueError, match="unknown wall rule 'thin'; known: threshold, ridge"):
        check_rule("thin")
    with pytest.raises(ValueError, match="expected a probability"):
        predicted_walls(np.zeros((4, 4)), 1.2, "ridge")
    with pytest.raises(ValueError, match="expected a 2-d map"):
        predicted_walls(np.zeros((2, 4, 4)), 0.3, "ridge")


def test_the_block_is_the_predictors_grid():
    assert BLOCK == FACTOR


def test_ensemble_reads_the_rule_and_the_metric_applies_it(tmp_path, small_map):
    """A manifest's wall_rule reaches the predictor, the simulator's metric and the quality
    tables; an unknown rule is named with its manifest."""
    import json
    from mapexrl.prediction.ensemble import EnsemblePredictor
    from mapexrl.simulator import Simulator
    folder = tmp_path / "w"
    folder.mkdir()
    manifest = {"model": {}, "members": []}             # no member is needed to read the cut
    (folder / "manifest.json").write_text(json.dumps(manifest))
    assert EnsemblePredictor(folder, device="cpu").wall_rule == "threshold"   # none recorded
    # the ridge needs a plain cut to keep for the solid-wall uses
    with pytest.raises(ValueError, match="manifest.json: no plain cut recorded"):
        calibrate.write_threshold([folder / "manifest.json"], 0.2, {}, rule="ridge")
    manifest["plain_wall_threshold"] = 0.2
    (folder / "manifest.json").write_text(json.dumps(manifest))
    calibrate.write_threshold([folder / "manifest.json"], 0.2, {"command": "test"}, rule="ridge")
    ens = EnsemblePredictor(folder, device="cpu")
    assert (ens.wall_threshold, ens.wall_rule) == (0.2, "ridge")
    assert ens.plain_cut == 0.2
    bare = {"model": {}, "members": [], "wall_threshold": 0.3, "wall_rule": "ridge"}
    (folder / "manifest.json").write_text(json.dumps(bare))
    # none recorded: the solid-wall uses fall back to the threshold
    assert EnsemblePredictor(folder, device="cpu").plain_cut == 0.3
    (folder / "manifest.json").write_text(json.dumps(manifest))
    sim = Simulator(small_map, ens)
    assert (sim.metric.threshold, sim.metric.rule) == (0.2, "ridge")
    mean = np.random.default_rng(0).random(small_map.shape).astype(np.float32)
    assert np.array_equal(ens.walls(mean), predicted_walls(mean, 0.2, "ridge"))
    manifest["wall_rule"] = "thin"
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"manifest.json: wall_rule 'thin' is not one of"):
        EnsemblePredictor(folder, device="cpu")
    with pytest.raises(ValueError, match="unknown wall rule"):
        calibrate.write_threshold([folder / "manifest.json"], 0.2, {}, rule="thin")


def test_a_ridge_ensemble_keeps_its_plain_cut_for_solid_walls(tmp_path, small_map):
    """Replacing a plain cut by the ridge keeps the old threshold as plain_wall_threshold: the
    metric thins, the lookahead's imagined building and error weights keep the solid cut."""
    import json
    from dataclasses import replace
    from mapexrl import imagined
    from mapexrl.config import Config
    from mapexrl.grid import OCCUPIED, UNKNOWN
    from mapexrl.maps import sample_starts
    from mapexrl.prediction.ensemble import EnsemblePredictor
    from mapexrl.simulator import Simulator
    folder = tmp_path / "w"
    folder.mkdir()
    path = folder / "manifest.json"
    path.write_text(json.dumps({"model": {}, "members": []}))
    calibrate.write_threshold([path], 0.35, {"command": "plain"})
    assert json.loads(path.read_text())["plain_wall_threshold"] == 0.35
    calibrate.write_threshold([path], 0.15, {"command": "ridge"}, rule="ridge")
    calibrate.write_threshold([path], 0.1, {"command": "ridge again"}, rule="ridge")
    m = json.loads(path.read_text())
    assert (m["wall_threshold"], m["wall_rule"], m["plain_wall_threshold"]) == (0.1, "ridge", 0.35)
    # a twin fine-tuned afresh (no cut of its own) takes the main's plain cut
    twin = tmp_path / "twin.json"
    twin.write_text(json.dumps({"model": {}, "members": []}))
    calibrate.write_threshold([path, twin], 0.1, {}, rule="ridge")
    assert json.loads(twin.read_text())["plain_wall_threshold"] == 0.35

    class Faint(EnsemblePredictor):   # the manifest's cuts with a fixed blurred mean
        def predict(self, observed):
            mean = np.full(observed.shape, 0.2, np.float32)
            mean[::7] = 0.6
            var = np.zeros_like(mean)
            known = observed != UNKNOWN
            mean[known] = observed[known] == OCCUPIED
            return mean, var
    ens = Faint(folder, device="cpu")
    assert (ens.plain_cut, ens.wall_threshold) == (0.35, 0.1)
    cfg = Config()   # no IoU stop: the faint walls may score high
    sim = Simulator(small_map, ens, replace(cfg, episode=replace(cfg.episode, iou_stop=2.0)))
    sim.reset(tuple(sample_starts(small_map, 3, seed=4)[0]))
    d = sim.decide()
    walls = imagined.imagined_walls(sim, d, "predicted")
    unknown = sim.observed == UNKNOWN
    assert np.array_equal(walls[unknown], d.mean[unknown] >= 0.35)   # not the metric's 0.1
    assert walls[unknown].any() and not walls[unknown].all()
    path.write_text(json.dumps({**m, "plain_wall_threshold": 2.0}))
    with pytest.raises(ValueError, match="manifest.json: plain_wall_threshold 2.0"):
        EnsemblePredictor(folder, device="cpu")


def test_metric_cuts_a_probability_map_by_its_rule(small_map):
    m = small_map
    obs = new_observed_map(m.shape)
    mean = to_fine(ndimage.gaussian_filter(block_mean(m.ground_truth.astype(np.float32)), 1.5),
                   m.shape).astype(np.float32)
    for rule in ("threshold", "ridge"):
        metric = IoUMetric(m.ground_truth, m.valid_space, wall_threshold=0.1, wall_rule=rule)
        assert metric(mean, obs) == metric(predicted_walls(mean, 0.1, rule), obs)
    with pytest.raises(ValueError, match="unknown wall rule"):
        IoUMetric(m.ground_truth, m.valid_space, wall_rule="thin")
