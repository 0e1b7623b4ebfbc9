"""Method and predictor names, parsed in mapexrl.registry only."""
from pathlib import Path

import pytest

from mapexrl import artifacts, registry
from mapexrl.planners import RULES, NearestFrontier


def test_predictor_names():
    assert registry.parse_predictor("ensemble").weights_dir == artifacts.PREDICTOR_WEIGHTS
    p = registry.parse_predictor("ensemble:weights/other")
    assert p.kind == "ensemble" and p.weights_dir == Path("weights/other") and p.learned
    held = registry.parse_predictor("ensemble_held_out")
    assert held.weights_dir_for("50052750") == artifacts.HELD_OUT_ROOT / "50052748"
    assert not registry.parse_predictor("observed").learned
    assert registry.parse_predictor("observed").weights_dir_for("50052750") is None
    with pytest.raises(ValueError, match="unknown predictor 'lama'.*ensemble:DIR"):
        registry.parse_predictor("lama")


def test_method_names(tmp_path):
    for name in RULES:
        assert registry.make_planner(name).name == name
    assert isinstance(registry.make_planner("mapexrl.planners:NearestFrontier"), NearestFrontier)
    with pytest.raises(ValueError, match="unknown method 'greedy'"):
        registry.check_method("greedy")
    with pytest.raises(ValueError, match="cannot load planner 'no.such:Thing'"):
        registry.check_method("no.such:Thing")
    with pytest.raises(ValueError, match="not a mapexrl.planners.Planner subclass"):
        registry.check_method("mapexrl.maps:Map")
    assert registry.missing_policy("no_pred", tmp_path) == tmp_path / "no_pred" / "policy.pt"
    assert registry.uses_torch("mapexrl", "observed") and registry.uses_torch("nearest", "ensemble")
    assert not registry.uses_torch("utility_greedy", "observed")


def test_custom_predictor_class():
    m = type("M", (), {"shape": (3, 3)})()
    p = registry.make_predictor("mapexrl.predictors:ObservedOnlyPredictor", m)
    assert p.name == "observed"
    with pytest.raises(ValueError, match="not a mapexrl.predictors.Predictor subclass"):
        registry.make_predictor("mapexrl.planners:NearestFrontier", m)


def test_committed_policy_loads_with_its_recorded_hash():
    """The committed policies were exported before the rl package: they load unchanged, and
    their hash is the one recorded in the Table II rows."""
    import pandas as pd
    rows = pd.read_csv(Path(__file__).resolve().parents[1] / "results" / "evaluation" / "ensemble"
                       / "episodes.csv")
    for name in ("mapexrl", "no_pred", "motion_primitive"):
        tags = registry.weights_tags(name, "ensemble")
        assert set(rows.loc[rows["method"] == name, "policy_sha"]) == {tags["policy_sha"]}
        assert registry.make_planner(name).model is not None
