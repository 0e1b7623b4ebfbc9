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


def test_lookahead_rules_and_policies_are_methods(tmp_path):
    planner = registry.make_planner("lookahead_optimistic_1")
    assert (planner.kind, planner.horizon, planner.name) == ("optimistic", 1, "lookahead_optimistic_1")
    assert registry.make_planner("lookahead_blend_3").uses_prediction
    assert registry.lookahead_method("lookahead_predicted_2") == ("predicted", 2)
    assert registry.lookahead_method("utility_greedy") is None
    for bad in ("lookahead_sideways_1", "lookahead_optimistic_0"):
        with pytest.raises(ValueError, match="lookahead_<kind>_<H> with kind one of"):
            registry.check_method(bad)
    assert set(registry.LOOKAHEAD_METHODS) <= set(registry.METHODS)
    assert not registry.uses_torch("lookahead_optimistic_1", "observed")
    assert registry.weights_tags("lookahead_optimistic_1", "observed")["policy_sha"] == ""
    # the trained lookahead policies: their own weights folder, their hash in each row
    assert (registry.missing_policy("mapexrl_plus_lookahead", tmp_path)
            == tmp_path / "mapexrl_plus_lookahead" / "policy.pt")
    planner = registry.make_planner("no_pred_plus_lookahead")
    assert planner.name == "no_pred_plus_lookahead" and not planner.uses_prediction
    tags = registry.weights_tags("mapexrl_plus_lookahead", "observed")
    assert tags["policy_sha"] == artifacts.content_sha(
        [artifacts.policy_path("mapexrl_plus_lookahead")])


def test_held_out_predictor_root(tmp_path, monkeypatch):
    p = registry.parse_predictor(f"ensemble_held_out:{tmp_path}")
    assert p.kind == "ensemble_held_out" and p.learned
    assert p.weights_dir_for("50052750") == tmp_path / "50052748"
    m = type("M", (), {"map_id": "50052750"})()
    with pytest.raises(FileNotFoundError, match=f"{tmp_path}/50052748: no building-held-out "
                                                "ensemble for map 50052750"):
        registry.make_predictor(f"ensemble_held_out:{tmp_path}", m)
    with pytest.raises(ValueError, match="not a KTH map of a known building"):
        registry.held_out_ensemble(type("M", (), {"map_id": "gen_7"})(), tmp_path)
    (tmp_path / "50052748").mkdir()
    (tmp_path / "50052748" / "manifest.json").write_text("{}")
    loaded = []
    monkeypatch.setattr(registry, "ensemble", lambda folder: loaded.append(folder) or "twin")
    assert registry.held_out_factory(tmp_path)(m) == "twin" and loaded == [tmp_path / "50052748"]
