"""Speed of the building-scale predictor (issue 14 item 3): one ensemble call on the largest test
map, three FFC U-Net members, fp32 and bf16, on 2 threads.

The figure depends on the architecture, not on the weights, so until the trained ensemble is
committed the members carry their initial weights (seeded); once ``weights/predictor_ffc`` has a
manifest, that ensemble is timed instead. Also the size of one member's weights.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import torch

from mapexrl.grid import new_observed_map
from mapexrl.lidar import Lidar
from mapexrl.maps import sample_starts
from mapexrl.prediction.ensemble import EnsemblePredictor, cpu_has_bf16
from mapexrl.prediction.ffc import FFCConfig, FFCUNet
from mapexrl.prediction.finetune import DEFAULT_FFC_WEIGHTS
from mapexrl.sources import maps_for

from .core import best_of, fig

#: the building-held-out members of the building-scale predictor, one folder per test building
FFC_HELD_OUT_ROOT = DEFAULT_FFC_WEIGHTS.parent / "predictor_ffc_held_out"


def _untrained_ensemble(folder: Path, n_members: int = 3) -> Path:
    cfg = FFCConfig()
    torch.manual_seed(0)
    members = []
    for k in range(n_members):
        (folder / f"member_{k}").mkdir(parents=True)
        torch.save(FFCUNet(cfg).state_dict(), folder / f"member_{k}" / "weights.pt")
        members.append({"dir": f"member_{k}"})
    (folder / "manifest.json").write_text(json.dumps({"model": cfg.to_dict(), "members": members}))
    return folder


def run(quick: bool = False) -> dict:
    m = max(maps_for("test").maps, key=lambda m: m.shape[0] * m.shape[1])
    obs = new_observed_map(m.shape)
    lidar = Lidar(m.shape)
    for s in sample_starts(m, 10, seed=0):
        lidar.scan(m.ground_truth, obs, s)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        trained = (DEFAULT_FFC_WEIGHTS / "manifest.json").exists()
        folder = DEFAULT_FFC_WEIGHTS if trained else _untrained_ensemble(Path(tmp) / "w")
        for precision in ("fp32",) + (("bf16",) if cpu_has_bf16() else ()):
            ens = EnsemblePredictor(folder, device="cpu", threads=2, precision=precision)
            ens.predict(obs)
            out[f"predictor_ffc_ensemble_call_ms_{precision}"] = fig(
                best_of(lambda: ens.predict(obs), 3 if quick else 10) * 1e3, "ms",
                "<= 150 ms (bf16 or fp32)")
        size = (folder / "member_0" / "weights.pt").stat().st_size
    out["predictor_ffc_member_weights_mb"] = fig(size / 1e6, "MB", "<= 10 MB")
    out["predictor_ffc_timed_trained_weights"] = fig(float(trained), "1 = trained ensemble")
    return out


def run_quality(quick: bool = False) -> dict:
    """Quality on the test maps (the bars of :mod:`.predictor`), prefix ``predictor_ffc``."""
    from . import predictor
    return predictor.run(quick, weights_dir=DEFAULT_FFC_WEIGHTS, prefix="predictor_ffc")


def run_held_out(quick: bool = False) -> dict:
    """The building-held-out quality, prefix ``predictor_ffc_held_out``."""
    from . import predictor
    return predictor.run_held_out(quick, root=FFC_HELD_OUT_ROOT, prefix="predictor_ffc_held_out")
