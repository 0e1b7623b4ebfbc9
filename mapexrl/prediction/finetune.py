"""The building-scale ensemble: members fine-tuned from the pretrained trunk on the training maps.

Each member starts from the trunk of :mod:`.pretrain` (generated plans only) and is fine-tuned on
crops of which ``kth_fraction`` come from its KTH training maps and the rest from fresh generated
plans (so it keeps what pretraining taught). Exploration snapshots are made on the fly by the same
LiDAR explorer as in pretraining, here on the KTH maps too. The members differ in kind, not only
in their maps: each has its own loss weighting (``pos_weight``), sharpening, crop size (context)
and seed (:data:`MEMBERS`). The ensemble is written in the format :class:`.ensemble.
EnsemblePredictor` reads (``manifest.json`` + ``member_k/weights.pt``), so it is used as the
predictor ``ensemble:weights/predictor_ffc``.

No test map is ever used: the KTH maps come from the fixed training split, and a building-held-out
ensemble also drops every floor of that building.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..config import REPO_ROOT
from ..maps import Map, split_ids
from ..sources import maps_for
from .ffc import FFCConfig
from .pretrain import (DEFAULT_TRUNK, GeneratedCrops, PlanEntry, PretrainConfig,
                       explore_snapshots, put_crop, read_trunk_meta, train_resumable,
                       trunk_model)
from .sets import ensemble_sets

DEFAULT_FFC_WEIGHTS = DEFAULT_TRUNK.parent


@dataclass(frozen=True)
class FinetuneConfig(PretrainConfig):
    """:class:`~.pretrain.PretrainConfig` with the fine-tuning's defaults and the KTH share."""

    steps: int = 900
    """900 since session 19 (300 before): chosen on the building-held-out validation of the nine
    training maps (docs/predictor.md, "Longer fine-tuning")."""
    lr: float = 5e-4
    pool_size: int = 16
    kth_fraction: float = 0.7
    """Share of the crops taken from the member's KTH training maps."""


#: the members, each a change of the fine-tuning config (loss weighting, sharpening, context, seed)
MEMBERS = (
    {"pos_weight": 1.0, "sharpen": 0.05, "seed": 1},
    {"pos_weight": 1.5, "sharpen": 0.10, "seed": 2},
    {"pos_weight": 0.75, "sharpen": 0.02, "crop": 320, "seed": 3},
)

PROFILES = {
    "quick": FinetuneConfig(steps=4, batch_size=2, crop=64, pool_size=2, checkpoint_every=2,
                            log_every=1),
    "paper": FinetuneConfig(),
}


class MixedCrops:
    """Crops from the member's KTH maps (fixed) and from a changing pool of generated plans."""

    def __init__(self, cfg: FinetuneConfig, kth: list[PlanEntry], rng: np.random.Generator,
                 state: dict | None = None):
        if not kth and cfg.kth_fraction > 0:
            raise ValueError("fine-tuning needs at least one training map")
        self.cfg, self.kth, self.rng = cfg, kth, rng
        # the generated plans continue after the trunk's seeds: a stream of its own per member
        self.generated = GeneratedCrops(replace(cfg, seed=cfg.seed + 100), rng, state)

    @property
    def plans_seen(self) -> int:
        return self.generated.plans_seen

    def state(self) -> dict:
        return self.generated.state()

    def refresh(self) -> None:
        self.generated.refresh()

    def sample(self, batch: int):
        n_kth = int(self.rng.binomial(batch, self.cfg.kth_fraction)) if self.kth else 0
        gx, gy, gw = self.generated.sample(batch - n_kth)
        c = self.cfg.crop
        x = torch.cat([torch.zeros(n_kth, 2, c, c), gx])
        y = torch.cat([torch.zeros(n_kth, 1, c, c), gy])
        w = torch.cat([torch.zeros(n_kth, 1, c, c), gw])
        for b in range(n_kth):
            entry = self.kth[int(self.rng.integers(len(self.kth)))]
            snap = explore_snapshots(entry, self.rng, 1)[0]
            r, cc = entry.building[self.rng.integers(len(entry.building))]
            xb = np.zeros((2, c, c), np.float32)
            xb[1] = 1.0
            yb = np.zeros((1, c, c), np.float32)
            wb = np.zeros((1, c, c), np.float32)
            put_crop(xb, yb, wb, snap, entry.target, entry.mask, r, cc, self.rng)
            x[b], y[b], w[b] = torch.from_numpy(xb), torch.from_numpy(yb), torch.from_numpy(wb)
        return x, y, w


def finetune_ensemble(maps_: list[Map], out_dir: str | Path = DEFAULT_FFC_WEIGHTS,
                      trunk_dir: str | Path = DEFAULT_TRUNK, profile: str = "paper",
                      held_out_building: str | None = None, members=MEMBERS,
                      progress: bool = True, max_minutes: float | None = None,
                      only: Sequence[int] | None = None, threads: int | None = None,
                      steps: int | None = None) -> Path | None:
    """Fine-tune every member from the trunk and write the manifest; resumable (finished members
    are kept, the member in progress resumes from its checkpoint). ``maps_``: the KTH training
    maps (a test map is an error). ``only``: fine-tune just these member indices and write no
    manifest (so that members can train in parallel processes; a last call without ``only``
    finds them finished and writes it). ``threads``: torch threads (default: the profile's).
    ``steps``: fine-tuning steps per member (default: the profile's; recorded in the manifest).
    Returns the weights folder, or None when ``max_minutes`` ended this call first or ``only``
    left members to do."""
    out, trunk_dir = Path(out_dir), Path(trunk_dir)
    test = set(split_ids("test"))
    bad = [m.map_id for m in maps_ if m.map_id in test]
    if bad:
        raise ValueError(f"test maps {bad} passed to the predictor's fine-tuning")
    trunk_meta = read_trunk_meta(trunk_dir)
    model_dict = trunk_meta["model"]
    model_cfg = FFCConfig(**{k: tuple(v) if isinstance(v, list) else v
                             for k, v in model_dict.items() if k != "arch"})
    by_id = {m.map_id: m for m in maps_}
    sets = ensemble_sets(len(members), held_out_building, kth_ids=list(by_id),
                         generated_seeds=())
    base = PROFILES[profile]
    if steps is not None:
        if steps < 1:
            raise ValueError(f"--steps {steps}: at least 1 fine-tuning step")
        base = replace(base, steps=steps)
    t0 = time.perf_counter()
    done = []
    if only is not None and not set(only) <= set(range(len(members))):
        raise ValueError(f"member indices {sorted(only)}: this ensemble has {len(members)}")
    for k, (st, recipe) in enumerate(zip(sets, members)):
        if only is not None and k not in only:
            continue
        cfg = replace(base, **recipe, **({"threads": threads} if threads else {}))
        entries = [PlanEntry(m=by_id[i]) for i in st.kth]
        left = None if max_minutes is None else max_minutes - (time.perf_counter() - t0) / 60
        if left is not None and left <= 0:
            return None
        w = train_resumable(
            out / f"member_{k}", trunk_model(trunk_dir, model_cfg), cfg,
            lambda rng, state, cfg=cfg, entries=entries: MixedCrops(cfg, entries, rng, state),
            f"fine-tune member {k}", "member.json",
            {"model": model_dict, "kth_maps": list(st.kth), "recipe": recipe,
             "trunk": str(trunk_dir.relative_to(out)) if trunk_dir.is_relative_to(out) else str(trunk_dir)},
            progress, left)
        if w is None:
            return None
        done.append({"dir": f"member_{k}", "kth_maps": list(st.kth), "recipe": recipe})
    if only is not None:
        return None
    members_meta = [json.loads((out / d["dir"] / "member.json").read_text()) for d in done]
    manifest = {"model": model_dict, "arch": "ffc_unet", "profile": profile,
                "held_out_building": held_out_building, "members": done,
                "finetune": asdict(base),
                "trunk": {k: trunk_meta[k] for k in ("plans_seen", "crops_seen", "train_time_s",
                                                     "config", "init_from", "total")
                          if k in trunk_meta},
                "finetune_time_s": round(sum(m["train_time_s"] for m in members_meta), 1)}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mapexrl.prediction.finetune",
                                description="Fine-tune the FFC ensemble members from the trunk "
                                            "(resumable: rerun to continue).")
    p.add_argument("--out", default=str(DEFAULT_FFC_WEIGHTS))
    p.add_argument("--trunk", default=str(DEFAULT_TRUNK))
    p.add_argument("--profile", choices=sorted(PROFILES), default="paper")
    p.add_argument("--held-out-building", default=None)
    p.add_argument("--data", default=None, help="folder of the KTH maps")
    p.add_argument("--max-minutes", type=float, default=None)
    p.add_argument("--members", default=None,
                   help="comma-separated member indices to fine-tune now (no manifest is written; "
                        "run once more without it when all are done)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default 2)")
    p.add_argument("--steps", type=int, default=None,
                   help=f"fine-tuning steps per member (default {PROFILES['paper'].steps})")
    a = p.parse_args(argv)
    maps_ = maps_for("train", a.data).maps
    members = MEMBERS[:1] if a.held_out_building else MEMBERS
    only = [int(k) for k in a.members.split(",")] if a.members else None
    done = finetune_ensemble(maps_, a.out, a.trunk, a.profile, a.held_out_building, members,
                             max_minutes=a.max_minutes, only=only, threads=a.threads,
                             steps=a.steps)
    print(f"finished: {done}" if done else ("members done; rerun without --members to write the "
                                             "manifest" if only else
                                             f"stopped after {a.max_minutes} min; rerun to continue"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
