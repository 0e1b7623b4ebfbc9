"""The building-scale predictor: FFC U-Net shapes and receptive field, on-the-fly exploration
snapshots, the committed loss, and resumable pretraining."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from mapexrl.grid import UNKNOWN
from mapexrl.prediction.ffc import FFCConfig, FFCUNet
from mapexrl.prediction.model import MapUNet, ModelConfig
from mapexrl.prediction.pretrain import (PROFILES, PlanEntry, committed_loss, explore_snapshots,
                                         pretrain_trunk)

SMALL = FFCConfig(widths=(4, 4, 8, 8, 8), n_ffc_blocks=1)


def test_output_matches_any_input_size():
    net = FFCUNet(SMALL).eval()
    with torch.inference_mode():
        for h, w in [(16, 16), (37, 53), (5, 70)]:
            assert net(torch.rand(2, 2, h, w)).shape == (2, 1, h, w)
        # bfloat16 (the FFT runs in float32 inside) gives the same shape and a close answer
        x = torch.rand(1, 2, 32, 48)
        a, b = net(x), net.to(torch.bfloat16)(x.to(torch.bfloat16)).float()
    assert b.shape == a.shape and torch.allclose(a, b, atol=0.3)


def _gradient_reach(net: torch.nn.Module, w: int) -> float:
    """|d out[0, 0, 8, 8] / d input| summed over the columns at least w - 64 cells away."""
    net.eval()
    x = torch.rand(1, 2, 32, w, generator=torch.Generator().manual_seed(1)).requires_grad_()
    net(x)[0, 0, 8, 8].backward()
    return float(x.grad[..., w - 64:].abs().sum())


def test_fourier_units_see_the_whole_map_and_the_dilated_unet_does_not():
    torch.manual_seed(0)
    w = 1024   # 205 m on the 0.2 m grid
    assert _gradient_reach(FFCUNet(SMALL), w) > 0
    assert _gradient_reach(MapUNet(ModelConfig(base_channels=4)), w) == 0


def test_parameter_count_of_the_default_network_fits_the_weights_bar():
    n = sum(p.numel() for p in FFCUNet().parameters())
    assert n * 4 <= 10e6   # at most 10 MB of float32 weights per member


def test_exploration_snapshots_grow_and_only_reveal_what_is_there():
    entry = PlanEntry(1_000_000)
    rng = np.random.default_rng(3)
    snaps = explore_snapshots(entry, rng, 3)
    assert len(snaps) == 3
    unknown = [int(s[1].sum()) for s in snaps]
    assert unknown == sorted(unknown, reverse=True)      # later snapshots know more
    full = snaps[-1]
    assert full[1].sum() < full[1].size * 4              # something was seen
    # an occupied count in a block needs a wall there in the ground truth
    assert not np.any((full[0] > 0) & (entry.target == 0))
    # the same random stream gives the same snapshots
    again = explore_snapshots(entry, np.random.default_rng(3), 3)
    assert all(np.array_equal(a, b) for a, b in zip(snaps, again))


def test_committed_loss_prefers_a_confident_free_answer_on_free_cells():
    target = torch.zeros(1, 1, 4, 4)
    weight = torch.ones(1, 1, 4, 4)
    unsure = committed_loss(torch.zeros(1, 1, 4, 4), target, weight, 1.0, 0.1)
    sure = committed_loss(torch.full((1, 1, 4, 4), -4.0), target, weight, 1.0, 0.1)
    assert sure < unsure
    # the entropy term is the binary entropy: log 2 per cell at p = 0.5
    only_entropy = committed_loss(torch.zeros(1, 1, 4, 4), target, weight, 1.0, 1.0) - \
        committed_loss(torch.zeros(1, 1, 4, 4), target, weight, 1.0, 0.0)
    assert abs(float(only_entropy) - np.log(2)) < 1e-5


def test_pretraining_resumes_to_the_same_weights(tmp_path):
    cfg = PROFILES["quick"]
    small = SMALL
    whole = pretrain_trunk(tmp_path / "whole", cfg, small, progress=False)
    assert pretrain_trunk(tmp_path / "split", cfg, small, progress=False,
                          stop_after_steps=2) is None
    assert (tmp_path / "split" / "checkpoint.pt").exists()
    with open(tmp_path / "split" / "train_log.csv", "a") as f:   # a step logged, then killed
        f.write("3,0.5,0.001,1.0,0.1,5\n")
    split = pretrain_trunk(tmp_path / "split", cfg, small, progress=False)
    a = torch.load(whole, weights_only=True)
    b = torch.load(split, weights_only=True)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not (tmp_path / "split" / "checkpoint.pt").exists()
    log = (tmp_path / "split" / "train_log.csv").read_text().strip().splitlines()
    assert [int(r.split(",")[0]) for r in log[1:]] == list(range(1, cfg.steps + 1))


def test_finetuned_ensemble_loads_as_a_predictor_and_refuses_test_maps(tmp_path):
    from mapexrl.grid import new_observed_map
    from mapexrl.prediction.ensemble import EnsemblePredictor
    from mapexrl.prediction.finetune import MEMBERS, finetune_ensemble
    from mapexrl.sources import generated_map
    from mapexrl.maps import Map, split_ids

    cfg = PROFILES["quick"]
    pretrain_trunk(tmp_path / "ens" / "trunk", cfg, SMALL, progress=False)
    maps_ = [generated_map(7), generated_map(8)]       # stand-ins for the training maps
    # members one at a time (as parallel processes would), then the manifest
    for k in (1, 0):
        assert finetune_ensemble(maps_, tmp_path / "ens", tmp_path / "ens" / "trunk", "quick",
                                 members=MEMBERS[:2], progress=False, only=[k], threads=1) is None
        assert (tmp_path / "ens" / f"member_{k}" / "weights.pt").exists()
        assert not (tmp_path / "ens" / "manifest.json").exists()
    w1 = (tmp_path / "ens" / "member_1" / "weights.pt").stat().st_mtime_ns
    out = finetune_ensemble(maps_, tmp_path / "ens", tmp_path / "ens" / "trunk", "quick",
                            members=MEMBERS[:2], progress=False)
    assert (tmp_path / "ens" / "member_1" / "weights.pt").stat().st_mtime_ns == w1   # not redone
    manifest = __import__("json").loads((out / "manifest.json").read_text())
    assert [m["recipe"] for m in manifest["members"]] == list(MEMBERS[:2])
    pred = EnsemblePredictor(out, device="cpu", precision="fp32")
    m = maps_[0]
    obs = new_observed_map(m.shape)
    obs[:20, :20] = 0.0
    mean, var = pred.predict(obs)
    assert mean.shape == var.shape == m.shape
    assert np.all(mean[:20, :20] == 0) and np.all(var[:20, :20] == 0)   # known cells copied
    assert 0 <= mean.min() and mean.max() <= 1 and var.max() > 0          # two members differ
    test_map = Map(split_ids("test")[0], m.ground_truth, m.valid_space, m.building_mask)
    with pytest.raises(ValueError, match="test maps"):
        finetune_ensemble([test_map], tmp_path / "bad", tmp_path / "ens" / "trunk", "quick")


def test_finetune_steps_override_is_trained_and_recorded(tmp_path):
    import json
    from mapexrl.prediction.finetune import MEMBERS, finetune_ensemble
    from mapexrl.sources import generated_map

    pretrain_trunk(tmp_path / "ens" / "trunk", PROFILES["quick"], SMALL, progress=False)
    maps_ = [generated_map(7)]
    steps = PROFILES["quick"].steps + 3
    out = finetune_ensemble(maps_, tmp_path / "ens", tmp_path / "ens" / "trunk", "quick",
                            members=MEMBERS[:1], progress=False, steps=steps)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["finetune"]["steps"] == steps
    log = (out / "member_0" / "train_log.csv").read_text().strip().splitlines()
    assert int(log[-1].split(",")[0]) == steps
    with pytest.raises(ValueError, match="at least 1"):
        finetune_ensemble(maps_, tmp_path / "bad", tmp_path / "ens" / "trunk", "quick",
                          members=MEMBERS[:1], progress=False, steps=0)


def test_a_broken_weights_file_gets_one_line_naming_it(tmp_path):
    from mapexrl.prediction.model import WeightsError, load_network

    model = SMALL.to_dict()
    path = tmp_path / "weights.pt"
    with pytest.raises(WeightsError, match="weights.pt: predictor weights missing"):
        load_network(path, model)
    torch.save(FFCUNet(SMALL).state_dict(), path)
    assert load_network(path, model) is not None
    path.write_bytes(path.read_bytes()[:1000])           # truncated
    with pytest.raises(WeightsError, match="weights.pt: not a readable torch weights file"):
        load_network(path, model)
    path.write_bytes(b"")                                # empty
    with pytest.raises(WeightsError, match="not a readable"):
        load_network(path, model)
    torch.save(FFCUNet(FFCConfig(widths=(4, 4, 8, 8, 16), n_ffc_blocks=1)).state_dict(), path)
    with pytest.raises(WeightsError, match="another architecture"):
        load_network(path, model)


def test_a_committed_portable_checkpoint_continues_the_run(tmp_path):
    from mapexrl.prediction.pretrain import export_portable_checkpoint

    cfg = PROFILES["quick"]
    whole = torch.load(pretrain_trunk(tmp_path / "whole", cfg, SMALL, progress=False),
                       weights_only=True)
    pretrain_trunk(tmp_path / "split", cfg, SMALL, progress=False, stop_after_steps=2)
    export_portable_checkpoint(tmp_path / "split")
    (tmp_path / "split" / "checkpoint.pt").unlink()          # a fresh clone has only resume.pt
    split = torch.load(pretrain_trunk(tmp_path / "split", cfg, SMALL, progress=False),
                       weights_only=True)
    assert not (tmp_path / "split" / "resume.pt").exists()
    # bfloat16 moments: close to the uninterrupted run, not necessarily identical
    for k in whole:
        if whole[k].is_floating_point():
            assert torch.allclose(whole[k], split[k], atol=1e-2), k


def test_held_out_training_follows_the_main_recipe(tmp_path):
    """For the building-scale predictor a held-out ensemble is one member fine-tuned from the
    main ensemble's trunk, without any floor of the building."""
    import json
    from mapexrl.maps import Map
    from mapexrl.prediction.finetune import MEMBERS, finetune_ensemble
    from mapexrl.prediction.held_out import train_held_out
    from mapexrl.sources import generated_map

    g = [generated_map(7), generated_map(8), generated_map(9)]
    # stand-ins named as training floors: two of building 50052748, one of another
    maps_ = [Map(i, m.ground_truth, m.valid_space, m.building_mask)
             for i, m in zip(("50052748", "50052751", "50015847"), g)]
    main = tmp_path / "main"
    pretrain_trunk(main / "trunk", PROFILES["quick"], SMALL, progress=False)
    finetune_ensemble(maps_, main, main / "trunk", "quick", members=MEMBERS[:1], progress=False)
    m = json.loads((main / "manifest.json").read_text())
    cuts = {"wall_threshold": 0.1, "wall_rule": "ridge", "plain_wall_threshold": 0.25}
    (main / "manifest.json").write_text(json.dumps({**m, **cuts}))
    out = train_held_out(main, tmp_path / "held" / "50052748", "50052748", "quick", maps_)
    manifest = json.loads((out / "manifest.json").read_text())
    assert {k: manifest[k] for k in cuts} == cuts   # the main's wall cut, not 0.5
    assert manifest["held_out_building"] == "50052748" and len(manifest["members"]) == 1
    assert manifest["members"][0]["kth_maps"] == ["50015847"]


def test_a_continuation_run_starts_from_the_finished_trunk(tmp_path):
    import json
    from dataclasses import replace
    cfg = PROFILES["quick"]
    first = pretrain_trunk(tmp_path / "t1", cfg, SMALL, progress=False)
    # at a zero learning rate the continuation must leave the first trunk's weights as they are
    # (batch-norm statistics still move in training mode)
    frozen = replace(cfg, init_from=str(tmp_path / "t1"), seed=1, lr=0.0, weight_decay=0.0)
    second = pretrain_trunk(tmp_path / "t2", frozen, SMALL, progress=False)
    a, b = torch.load(first, weights_only=True), torch.load(second, weights_only=True)
    learned = [k for k in a if "running_" not in k and "num_batches" not in k]
    assert len(learned) > 10
    assert all(torch.equal(a[k], b[k]) for k in learned)
    meta = json.loads((tmp_path / "t2" / "trunk.json").read_text())
    assert meta["init_from"]["crops_seen"] == cfg.steps * cfg.batch_size
    assert meta["total"]["crops_seen"] == 2 * cfg.steps * cfg.batch_size
    # a real continuation moves them; a third run sums the whole chain
    moved = pretrain_trunk(tmp_path / "t3", replace(cfg, init_from=str(tmp_path / "t2"), seed=2),
                           SMALL, progress=False)
    c = torch.load(moved, weights_only=True)
    assert any(not torch.equal(a[k], c[k]) for k in learned)
    meta3 = json.loads((tmp_path / "t3" / "trunk.json").read_text())
    assert meta3["total"]["crops_seen"] == 3 * cfg.steps * cfg.batch_size


def test_a_continuation_refuses_a_foreign_or_missing_trunk(tmp_path):
    from dataclasses import replace
    cfg = PROFILES["quick"]
    pretrain_trunk(tmp_path / "t1", cfg, SMALL, progress=False)
    other = FFCConfig(widths=(4, 4, 8, 8, 16), n_ffc_blocks=1)
    with pytest.raises(ValueError, match="architecture"):
        pretrain_trunk(tmp_path / "t2", replace(cfg, init_from=str(tmp_path / "t1")), other,
                       progress=False)
    with pytest.raises(FileNotFoundError, match="no finished pretrained trunk"):
        pretrain_trunk(tmp_path / "t3", replace(cfg, init_from=str(tmp_path / "nothing")), SMALL,
                       progress=False)
    with pytest.raises(ValueError, match="output folder"):
        pretrain_trunk(tmp_path / "t1", replace(cfg, init_from=str(tmp_path / "t1")), SMALL,
                       progress=False)
