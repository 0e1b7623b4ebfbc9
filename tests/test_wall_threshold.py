"""The predictor's wall threshold: the metric's precedence, the simulator and the quality tables
use it, the ensemble reads it from its manifest, and the calibration chooses and records it."""
import json

import numpy as np
import pandas as pd
import pytest

from mapexrl.config import Config, MetricConfig
from mapexrl.grid import new_observed_map
from mapexrl.metrics import IoUMetric
from mapexrl.predictors import FixedPredictor
from mapexrl.prediction import calibrate
from mapexrl.simulator import Simulator


def faint(m, p=0.4):
    """A predictor whose mean is ``p`` on every true wall and 0 elsewhere."""
    mean = m.ground_truth.astype(np.float32) * p
    return FixedPredictor(mean, np.zeros_like(mean))


def test_metric_threshold_precedence(small_map):
    m = small_map
    obs = new_observed_map(m.shape)
    mean = faint(m).mean
    assert IoUMetric(m.ground_truth, m.valid_space)(mean, obs) == 0.0          # 0.4 < 0.5
    assert IoUMetric(m.ground_truth, m.valid_space, wall_threshold=0.3)(mean, obs) == 1.0
    # a threshold set in the config overrides the predictor's
    cfg = MetricConfig(occupied_threshold=0.5)
    assert IoUMetric(m.ground_truth, m.valid_space, cfg, wall_threshold=0.3)(mean, obs) == 0.0
    with pytest.raises(ValueError, match="probability in"):
        IoUMetric(m.ground_truth, m.valid_space, wall_threshold=1.0)


def test_simulator_iou_uses_the_predictors_threshold(small_map):
    m = small_map
    low = faint(m)
    low.wall_threshold = 0.3
    start = np.argwhere(m.rooms & ~m.ground_truth)[0]
    ious = []
    for p in (faint(m), low):
        sim = Simulator(m, p, Config())
        sim.reset(start)
        ious.append(sim.evaluate_iou())
    assert ious[1] == pytest.approx(1.0) and ious[0] < 0.5


def test_quality_binarises_at_the_threshold(small_map):
    from mapexrl.prediction.quality import evaluate_quality
    m = small_map
    low = faint(m)
    low.wall_threshold = 0.3
    snap = {"map": m.map_id, "start_index": 0, "planner": "none", "level": 0.2, "coverage": 0.0,
            "observed": new_observed_map(m.shape)}
    q = evaluate_quality([m], [snap], {"at 0.5": faint(m), "at 0.3": low}, progress=False)
    iou = q.set_index("method")["iou"]
    assert iou["at 0.3"] == pytest.approx(1.0) and iou["at 0.5"] == 0.0


def test_choose_the_best_mean_over_levels_ties_nearest_half():
    rows = []
    for thr, ious in {0.3: (0.50, 0.70), 0.4: (0.45, 0.80), 0.5: (0.40, 0.60), 0.6: (0.45, 0.80)}.items():
        for level, iou in zip((0.2, 0.4), ious):
            rows.append({"snapshot": level, "level": level, "threshold": thr, "iou": iou})
    df = pd.DataFrame(rows)
    t = calibrate.table(df)
    assert t.loc[0.4, "mean"] == pytest.approx(0.625)
    # 0.4 and 0.6 tie on the mean (0.625 > 0.6): the one nearer 0.5 ... both 0.1 away -> the lower
    assert calibrate.choose(df) == 0.4
    df.loc[(df.threshold == 0.6) & (df.level == 0.4), "iou"] = 0.81
    assert calibrate.choose(df) == 0.6
    with pytest.raises(ValueError, match="no snapshots"):
        calibrate.choose(df.iloc[:0])


def test_sweep_finds_a_faint_predictors_threshold(small_map):
    """A predictor that is right but faint (walls at 0.4): the sweep's best cut is below 0.4."""
    df = calibrate.sweep([small_map], lambda m: faint(m), thresholds=(0.3, 0.35, 0.45, 0.5),
                         n_starts=1, levels=(0.2,), progress=False)
    assert set(df.threshold) == {0.3, 0.35, 0.45, 0.5} and len(df) % 4 == 0 and len(df) > 0
    assert calibrate.choose(df) == 0.35   # 0.3 and 0.35 tie at IoU 1; 0.35 is nearer 0.5
    assert (df[df.threshold >= 0.45].iou < 1.0).all()


def test_write_threshold_and_the_ensemble_reads_it(tmp_path):
    from mapexrl.prediction.ensemble import EnsemblePredictor
    main = tmp_path / "w"
    twin = tmp_path / "w_held_out" / "50052748"
    for d in (main, twin):
        d.mkdir(parents=True)
        (d / "manifest.json").write_text(json.dumps({"model": {}, "members": []}))
    paths = calibrate.manifests(main, tmp_path / "w_held_out")
    assert paths == [main / "manifest.json", twin / "manifest.json"]
    calibrate.write_threshold(paths, 0.35, {"command": "x"})
    for p in paths:
        assert json.loads(p.read_text())["wall_threshold"] == 0.35
    assert EnsemblePredictor(main, device="cpu").wall_threshold == 0.35
    (main / "manifest.json").write_text(json.dumps({"model": {}, "members": [], "wall_threshold": 1.5}))
    with pytest.raises(ValueError, match="manifest.json: wall_threshold 1.5"):
        EnsemblePredictor(main, device="cpu")
    (main / "manifest.json").write_text(json.dumps({"model": {}, "members": []}))
    assert EnsemblePredictor(main, device="cpu").wall_threshold == 0.5
    with pytest.raises(ValueError, match="probability"):
        calibrate.write_threshold(paths, 0.0, {})
    with pytest.raises(FileNotFoundError, match="no manifest"):
        calibrate.write_threshold([tmp_path / "none" / "manifest.json"], 0.4, {})


def test_calibrate_names_a_missing_twin_and_a_missing_ensemble(tmp_path):
    from types import SimpleNamespace
    make = calibrate.held_out_factory(tmp_path)
    with pytest.raises(SystemExit, match="50052748: no building-held-out ensemble for map 50052750"):
        make(SimpleNamespace(map_id="50052750"))
    with pytest.raises(SystemExit, match="no ensemble here"):
        calibrate.main(["--weights", str(tmp_path / "nowhere")])
