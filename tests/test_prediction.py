import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mapexrl.grid import OCCUPIED, UNKNOWN, new_observed_map
from mapexrl.lidar import Lidar
from mapexrl.maps import Map, sample_starts, split_ids
from mapexrl.prediction import data as pdata
from mapexrl.prediction import train as ptrain
from mapexrl.prediction.ensemble import EnsemblePredictor
from mapexrl.prediction.model import MapUNet, ModelConfig
from mapexrl.prediction.quality import auroc, thicken_prediction
from mapexrl.prediction.sets import ensemble_sets

TINY = ModelConfig(base_channels=4, dilations=(1, 2))


@pytest.fixture(scope="module")
def snapshots(small_map, tmp_path_factory):
    cfg = pdata.DataConfig(planners=("nearest",), starts_per_map=1, budget_steps=60)
    return [pdata.map_snapshots(small_map, cfg, tmp_path_factory.mktemp("cache"))]


def train(snapshots, out, steps=12, seed=0, **kw):
    cfg = ptrain.TrainConfig(steps=steps, batch_size=4, crop=32, seed=seed, log_every=2,
                             checkpoint_every=5, threads=1, **kw)
    return ptrain.train_member(snapshots, out, cfg, TINY, progress=False)


def make_ensemble(snapshots, root, n=3):
    members = []
    for k in range(n):
        train(snapshots, root / f"member_{k}", seed=k)
        members.append({"dir": f"member_{k}"})
    (root / "manifest.json").write_text(json.dumps({"model": TINY.to_dict(), "members": members}))
    return root


def test_snapshots_cached_and_shaped(small_map, tmp_path):
    cfg = pdata.DataConfig(planners=("nearest",), starts_per_map=1, budget_steps=40)
    a = pdata.map_snapshots(small_map, cfg, tmp_path)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    b = pdata.map_snapshots(small_map, cfg, tmp_path)  # from the cache
    assert files[0].stat().st_mtime_ns == mtime and np.array_equal(a.inputs, b.inputs)
    h, w = (small_map.shape[0] + 1) // 2, (small_map.shape[1] + 1) // 2
    assert a.inputs.shape[1:] == (2, h, w) and a.target.shape == (h, w)
    assert a.inputs.max() <= 4 and np.all(np.diff(a.coverage) > 0)
    # a different config is a different cache entry
    pdata.map_snapshots(small_map, pdata.DataConfig(planners=("nearest",), starts_per_map=1,
                                                    budget_steps=41), tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 2


def test_coarse_input_counts():
    obs = np.full((3, 3), UNKNOWN, np.float32)
    obs[0, 0] = OCCUPIED
    obs[0, 1] = 0.0
    x = pdata.coarse_input(obs)
    assert x.shape == (2, 2, 2)
    assert x[0].tolist() == [[1, 0], [0, 0]]
    assert x[1].tolist() == [[2, 4], [4, 4]]  # beyond the edge counts as unknown


def test_never_touches_a_test_map(small_map, tmp_path):
    test_id = split_ids("test")[0]
    fake = Map(test_id, small_map.ground_truth, small_map.valid_space, small_map.building_mask)
    with pytest.raises(ValueError, match="test map"):
        pdata.map_snapshots(fake, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="test maps"):
        pdata.build_dataset([small_map, fake], cache_dir=tmp_path, progress=False)
    for held in (None, "50015847", "50010535", "50037764", "50052748"):
        for s in ensemble_sets(3, held):
            assert not set(s.kth) & set(split_ids("test"))
            if held:
                from mapexrl.maps import building_of
                assert all(building_of(i) != held for i in s.kth)
    sets = ensemble_sets(3)
    assert len({s.kth for s in sets}) == 3  # three different subsets


def test_model_shapes_any_size():
    net = MapUNet(TINY).eval()
    for h, w in ((32, 32), (37, 61), (9, 200)):
        assert net(torch.zeros(1, 2, h, w)).shape == (1, 1, h, w)


def test_tiny_training_lowers_loss(snapshots, tmp_path):
    train(snapshots, tmp_path, steps=40, lr=5e-3)
    import pandas as pd
    log = pd.read_csv(tmp_path / "train_log.csv")
    assert len(log) == 20
    assert log.loss.iloc[-3:].mean() < log.loss.iloc[:3].mean()
    meta = json.loads((tmp_path / "member.json").read_text())
    assert meta["n_parameters"] > 0 and meta["maps"] == [snapshots[0].map_id]


def test_same_seed_same_weights_and_resume(snapshots, tmp_path, monkeypatch):
    a = torch.load(train(snapshots, tmp_path / "a", seed=3), weights_only=True)
    b = torch.load(train(snapshots, tmp_path / "b", seed=3), weights_only=True)
    c = torch.load(train(snapshots, tmp_path / "c", seed=4), weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    # interrupted after the step-5 checkpoint, then rerun: the same weights as uninterrupted
    calls = {"n": 0}
    original = ptrain.CropSampler.sample

    def flaky(self, batch):
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        return original(self, batch)

    monkeypatch.setattr(ptrain.CropSampler, "sample", flaky)
    with pytest.raises(KeyboardInterrupt):
        train(snapshots, tmp_path / "d", seed=3)
    assert (tmp_path / "d" / "checkpoint.pt").exists()
    monkeypatch.setattr(ptrain.CropSampler, "sample", original)
    d = torch.load(train(snapshots, tmp_path / "d", seed=3), weights_only=True)
    assert all(torch.equal(a[k], d[k]) for k in a)
    assert not (tmp_path / "d" / "checkpoint.pt").exists()
    # the log has each step once (step 6 was logged before the interruption and again after)
    import pandas as pd
    log_a, log_d = (pd.read_csv(tmp_path / x / "train_log.csv") for x in ("a", "d"))
    assert list(log_d.step) == list(log_a.step) == [2, 4, 6, 8, 10, 12]
    assert np.allclose(log_d.loss, log_a.loss)


def test_ensemble_contract_and_round_trip(snapshots, small_map, tmp_path):
    root = make_ensemble(snapshots, tmp_path)
    p = EnsemblePredictor(root, device="cpu")
    obs = new_observed_map(small_map.shape)
    Lidar(small_map.shape).scan(small_map.ground_truth, obs, sample_starts(small_map, 1, 0)[0])
    mean, var = p.predict(obs)
    assert mean.shape == obs.shape == var.shape and mean.dtype == var.dtype == np.float32
    known = obs != UNKNOWN
    assert np.array_equal(mean[known], (obs[known] == OCCUPIED).astype(np.float32))
    assert (var >= 0).all() and (var[known] == 0).all() and var[~known].max() > 0
    assert (mean >= 0).all() and (mean <= 1).all()
    m2, v2 = EnsemblePredictor(root, device="cpu").predict(obs)  # reload: identical
    assert np.array_equal(mean, m2) and np.array_equal(var, v2)
    with pytest.raises(FileNotFoundError, match="no predictor weights"):
        EnsemblePredictor(tmp_path / "nowhere")


def test_precision_is_fp32_unless_asked_whatever_the_cpu(snapshots, small_map, tmp_path, monkeypatch):
    """Episodes must not depend on the CPU: fp32 by default, bf16 only when asked for (by the
    argument or $MAPEXRL_PREDICTOR_PRECISION), a bad value named in one line."""
    from mapexrl.prediction import ensemble as ens_mod
    root = make_ensemble(snapshots, tmp_path)
    monkeypatch.delenv(ens_mod.PRECISION_ENV, raising=False)
    monkeypatch.setattr(ens_mod, "cpu_has_bf16", lambda: True)   # as on a CPU with AVX512-BF16
    assert EnsemblePredictor(root, device="cpu").precision == "fp32"
    assert EnsemblePredictor(root, device="cpu", precision="auto").precision == "bf16"
    monkeypatch.setenv(ens_mod.PRECISION_ENV, "bf16")
    p = EnsemblePredictor(root, device="cpu")
    assert p.precision == "bf16" and p.dtype == torch.bfloat16
    assert EnsemblePredictor(root, device="cpu", precision="fp32").precision == "fp32"
    monkeypatch.setattr(ens_mod, "cpu_has_bf16", lambda: False)
    monkeypatch.setenv(ens_mod.PRECISION_ENV, "auto")
    assert EnsemblePredictor(root, device="cpu").precision == "fp32"
    monkeypatch.setenv(ens_mod.PRECISION_ENV, "half")
    with pytest.raises(ValueError, match="MAPEXRL_PREDICTOR_PRECISION='half'"):
        EnsemblePredictor(root, device="cpu")
    with pytest.raises(ValueError, match="precision must be one of"):
        EnsemblePredictor(root, device="cpu", precision="fp16")


def test_quality_helpers():
    obs = np.full((12, 12), UNKNOWN, np.float32)
    obs[6, 6] = OCCUPIED
    obs[0, 0] = 0.0
    t = thicken_prediction(obs, 2)
    assert t[4:9, 4:9].all() and t.sum() == 25
    assert auroc(np.array([0.1, 0.2, 0.9, 0.8]), np.array([0, 0, 1, 1])) == 1.0
    assert auroc(np.array([0.5, 0.5]), np.array([0, 1])) == 0.5


def test_held_out_predictor_picks_the_building_ensemble(snapshots, tmp_path, monkeypatch):
    """``ensemble_held_out`` gives each test map the ensemble that never saw its building."""
    from types import SimpleNamespace

    import shutil

    from mapexrl import artifacts
    from mapexrl.registry import make_predictor
    root = make_ensemble(snapshots, tmp_path / "e")
    shutil.copytree(root, tmp_path / "held" / "50052748")
    monkeypatch.setattr(artifacts, "HELD_OUT_ROOT", tmp_path / "held")
    p = make_predictor("ensemble_held_out", SimpleNamespace(map_id="50052750"))
    assert isinstance(p, EnsemblePredictor) and p.weights_dir == tmp_path / "held" / "50052748"
    with pytest.raises(FileNotFoundError, match="--building 50015847 --train"):
        make_predictor("ensemble_held_out", SimpleNamespace(map_id="50015847"))


def test_quality_auroc_forgives_what_the_metric_forgives(small_map):
    """Walls shifted by one cell are wrong cell by cell but right for the 50 cm metric; only a
    hallucinated wall far from every true one stays wrong. Variance on that wall alone: the
    tolerant AUROC is 1, the strict one is not."""
    from mapexrl.metrics import dilate
    from mapexrl.prediction.quality import evaluate_quality, quality_table
    from mapexrl.predictors import FixedPredictor
    gt = small_map.ground_truth
    free = ~dilate(gt, 15) & small_map.building_mask
    r, c = np.argwhere(free)[len(np.argwhere(free)) // 2]
    blob = np.zeros_like(gt)
    blob[r - 1:r + 2, c - 1:c + 2] = True
    mean = (np.roll(gt, 1, axis=0) | blob).astype(np.float32)
    snap = {"map": small_map.map_id, "start_index": 0, "planner": "none", "level": 0.2,
            "coverage": 0.0, "observed": new_observed_map(small_map.shape)}
    q = evaluate_quality([small_map], [snap], {"shifted": FixedPredictor(mean, blob.astype(np.float32))})
    row = q[q.method == "shifted"].iloc[0]
    assert row.auroc_tol == 1.0 and 0.5 <= row.auroc < 0.9
    t = quality_table(q)
    assert t.loc[0.2, "shifted AUROC (50 cm)"] == 1.0 and t.loc[0.2, "shifted - observed"] > 0


def test_held_out_summary_side_by_side(tmp_path):
    """The leakage report: both ensembles per coverage level, MapEx on the test maps only, and
    the MapEx rewards paired by start."""
    import pandas as pd
    from mapexrl.maps import split_ids
    from mapexrl.prediction import held_out
    (tmp_path / "predictor").mkdir()
    with pytest.raises(FileNotFoundError, match="--building 50052748 --train"):
        held_out.summary(tmp_path)
    for k, b in enumerate(held_out.test_buildings()):
        rows = [{"map": b, "start_index": 0, "planner": "nearest", "level": 0.4, "coverage": 0.4,
                 "method": m, "iou": v, "auroc": np.nan if m in ("observed", "thicken") else 0.6}
                for m, v in (("observed", 0.4), ("thicken", 0.5), ("ensemble", 0.6),
                             ("ensemble_held_out", 0.5 + 0.02 * k))]
        pd.DataFrame(rows).to_csv(tmp_path / "predictor" / f"held_out_{b}.csv", index=False)
    test = split_ids("test")
    for pred, reward in (("ensemble", 100.0), ("ensemble_held_out", 90.0)):
        (tmp_path / "evaluation" / pred).mkdir(parents=True)
        ep = pd.DataFrame({"method": "mapex", "map": test + ["50015847"], "start_index": 0,
                           "reward": reward, "final_iou": 0.5})
        ep.loc[len(test), "reward"] = 10_000.0  # a training-map row: must be left out
        ep.to_csv(tmp_path / "evaluation" / pred / "episodes.csv", index=False)
    text = held_out.summary(tmp_path)
    assert "5/5 test episodes" in text and "10000" not in text
    # paired by (map, start): every held-out episode 10 below its main-ensemble twin
    assert "| MapEx reward difference |" in text and "| -10.0 ± 0.0 (5) |" in text
    q = pd.read_csv(tmp_path / "predictor" / "held_out.csv")
    assert q[q.method == "ensemble_held_out"].iou.mean() == pytest.approx(0.53)
    assert "| 0.400 | 0.400 | 0.500 | 0.600 | 0.530 |" in text



def test_held_out_summary_of_another_folder_leaves_the_default_alone(tmp_path):
    """``--summary --results DIR`` (a variant's twins) reads and writes DIR only, without the
    committed ensemble's MapEx rows."""
    import pandas as pd
    from mapexrl.prediction import held_out
    other = tmp_path / "predictor_variant"
    other.mkdir()
    for b in held_out.test_buildings():
        pd.DataFrame([{"map": b, "start_index": 0, "planner": "nearest", "level": 0.4,
                       "coverage": 0.4, "method": m, "iou": v, "auroc": np.nan}
                      for m, v in (("observed", 0.4), ("thicken", 0.5), ("ensemble", 0.6),
                                   ("ensemble_held_out", 0.55))]
                     ).to_csv(other / f"held_out_{b}.csv", index=False)
    (tmp_path / "evaluation" / "ensemble").mkdir(parents=True)
    pd.DataFrame({"method": ["mapex"], "map": ["x"], "start_index": [0], "reward": [1.0],
                  "final_iou": [0.5]}).to_csv(tmp_path / "evaluation" / "ensemble" / "episodes.csv")
    text = held_out.summary(tmp_path, quality_dir=other)
    assert (other / "held_out.md").exists() and not (tmp_path / "predictor").exists()
    assert "MapEx" not in text
