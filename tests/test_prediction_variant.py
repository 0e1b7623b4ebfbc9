import json

import pytest

from mapexrl.prediction import held_out, variant
from mapexrl.prediction.train import PROFILES, TrainConfig


def test_variant_config_changes_only_what_is_given():
    cfg = variant.variant_config(pos_weight=1.0, threads=1)
    assert cfg.pos_weight == 1.0 and cfg.threads == 1
    assert cfg.steps == PROFILES["paper"].steps and cfg.crop == PROFILES["paper"].crop
    with pytest.raises(ValueError, match="pos_weight 0"):
        variant.variant_config(pos_weight=0.0)


def test_bad_member_indices_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"member indices \[3\]"):
        variant.train_variant(tmp_path, TrainConfig(), members=[0, 3])


def test_cli_rejects_bad_members(capsys):
    with pytest.raises(SystemExit):
        variant.main(["--out", "x", "--members", "a,b"])
    assert "--members" in capsys.readouterr().err


def test_held_out_twins_take_the_recipe_of_the_manifest():
    main = json.loads((held_out.REPO_ROOT / "weights" / "predictor" / "manifest.json").read_text())
    assert held_out.recipe_of(main) == TrainConfig(**main["train"])
    changed = {**main, "train": {**main["train"], "pos_weight": 1.0, "unknown_key": 3}}
    assert held_out.recipe_of(changed).pos_weight == 1.0
    assert held_out.recipe_of({"model": {}}) == PROFILES["paper"]


def test_held_out_twins_record_the_main_ensembles_wall_threshold(tmp_path, monkeypatch):
    """train_held_out hands the main manifest's wall threshold to the twin's manifest; a variant
    (a new recipe) is uncalibrated."""
    from mapexrl.prediction import ensemble as ens
    seen = {}

    def fake_train_ensemble(out, **kw):
        seen.update(kw)
        return out

    monkeypatch.setattr(held_out, "train_ensemble", fake_train_ensemble)
    main = tmp_path / "main"
    main.mkdir()
    manifest = json.loads((held_out.REPO_ROOT / "weights" / "predictor" / "manifest.json").read_text())
    (main / "manifest.json").write_text(json.dumps({**manifest, "wall_threshold": 0.3}))
    held_out.train_held_out(main, tmp_path / "twin", "50052748")
    assert seen["wall_threshold"] == 0.3 and seen["held_out_building"] == "50052748"
    assert (seen["wall_rule"], seen["plain_wall_threshold"]) == ("ridge", 0.35)
    # an older main with the plain cut only: its twins cut plainly at its threshold
    old = {k: v for k, v in manifest.items() if k not in ("wall_rule", "plain_wall_threshold")}
    (main / "manifest.json").write_text(json.dumps({**old, "wall_threshold": 0.3}))
    held_out.train_held_out(main, tmp_path / "twin", "50052748")
    assert (seen["wall_threshold"], seen["wall_rule"], seen["plain_wall_threshold"]) == \
        (0.3, "threshold", 0.3)
    monkeypatch.setattr(variant, "train_ensemble", fake_train_ensemble)
    variant.train_variant(tmp_path / "v", TrainConfig())
    assert (seen["wall_threshold"], seen["wall_rule"], seen["plain_wall_threshold"]) == \
        (0.5, "threshold", 0.5)
    assert ens.WALL_THRESHOLDS["paper"] == manifest["wall_threshold"]
