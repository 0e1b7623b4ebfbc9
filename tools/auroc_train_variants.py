"""Do differently *trained* ensembles rank their wrong cells better? A diagnostic for the AUROC bar
(docs/deviations.md). 3-member ensembles, trained at an equal, reduced budget (500 steps per
member instead of 1600; the members' map subsets as in mapexrl.prediction.sets), scored on the
test snapshots of mapexrl.prediction.quality beside the committed ensemble:

* ``base``: independent members, as committed (pos_weight 2 for every member);
* ``posw``: independent members with pos_weight 1 / 2 / 5, so that they disagree on how readily
  a possible wall is called a wall; ``posw_wide`` and ``posw_xwide``: the same with 0.5 / 2 / 8 and
  0.25 / 2 / 16;
* ``wta``: the three members trained jointly with a relaxed winner-takes-all loss (stochastic
  multiple-choice learning): per crop, among the members whose subset holds the crop's map, the
  one with the lowest loss gets weight 0.9 and the other 0.1, so members specialise on different
  hypotheses.

    python tools/auroc_train_variants.py [--steps 500] [--dir work/auroc]
        # trains what is missing (about 12 min per ensemble on 2 cores), then
        # writes results/predictor/auroc_train_variants.{md,csv}

Ensembles are kept in ``--dir`` (not committed) and reused when their manifest exists.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mapexrl import evaluation
from mapexrl.config import REPO_ROOT
from mapexrl.prediction import quality
from mapexrl.prediction.data import DataConfig
from mapexrl.prediction.ensemble import (DEFAULT_WEIGHTS, EnsemblePredictor, member_datasets,
                                         member_map_ids)
from mapexrl.prediction.model import MapUNet, ModelConfig
from mapexrl.prediction.sets import PREDICTOR_GENERATED_SEEDS
from mapexrl.prediction.train import CropSampler, TrainConfig, train_member
from mapexrl.sources import maps_for
from mapexrl.tables import df_to_markdown

POS_WEIGHTS = {"base": (2.0, 2.0, 2.0), "posw": (1.0, 2.0, 5.0), "posw_wide": (0.5, 2.0, 8.0),
               "posw_xwide": (0.25, 2.0, 16.0)}


def member_data():
    """The main ensemble's training snapshots (the pipeline's cache) and each member's map ids."""
    data, sets, _ = member_datasets(DataConfig(seed=0), PREDICTOR_GENERATED_SEEDS, progress=False)
    return data, [member_map_ids(st) for st in sets]


def train_wta(data, member_ids, out: Path, steps: int, eps: float = 0.1, seed: int = 0,
              batch: int = 16, lr: float = 2e-3) -> dict:
    torch.set_num_threads(2)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    ids = sorted({i for m in member_ids for i in m})
    eligible = torch.tensor([[i in set(m) for m in member_ids] for i in ids])  # [maps, K]
    samplers = [CropSampler([data[i]], 128, rng) for i in ids]
    nets = [MapUNet(ModelConfig()).to(memory_format=torch.channels_last) for _ in member_ids]
    opt = torch.optim.AdamW([p for n in nets for p in n.parameters()], lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    wins = np.zeros(len(nets))
    for _ in range(steps):
        idx = rng.integers(len(ids), size=batch)
        x, y, w = (torch.cat(t) for t in zip(*[samplers[i].sample(1) for i in idx]))
        x = x.contiguous(memory_format=torch.channels_last)
        # per crop and member: the masked BCE of that crop alone (train.masked_bce per crop)
        per = torch.stack([
            F.binary_cross_entropy_with_logits(n(x), y, weight=w, pos_weight=torch.tensor(2.0),
                                               reduction="none").sum((1, 2, 3))
            / w.sum((1, 2, 3)).clamp_min(1.0) for n in nets], 1)
        el = eligible[torch.as_tensor(idx)]
        win = per.detach().masked_fill(~el, float("inf")).argmin(1)
        wt = torch.where(el, eps / (el.sum(1, keepdim=True) - 1).clamp_min(1), torch.zeros_like(per))
        wt[torch.arange(batch), win] = 1 - eps
        loss = (wt * per).sum() / batch
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        wins += np.bincount(win.numpy(), minlength=len(nets))
    for k, n in enumerate(nets):
        (out / f"member_{k}").mkdir(parents=True, exist_ok=True)
        torch.save(n.state_dict(), out / f"member_{k}" / "weights.pt")
    return {"crops_won_per_member": wins.tolist()}


def train_variant(variant: str, out: Path, steps: int) -> None:
    if (out / "manifest.json").exists():
        return
    data, member_ids = member_data()
    t0 = time.perf_counter()
    extra = {}
    if variant == "wta":
        extra = train_wta(data, member_ids, out, steps)
    else:
        for k, ids in enumerate(member_ids):
            cfg = TrainConfig(steps=steps, seed=k, pos_weight=POS_WEIGHTS[variant][k],
                              checkpoint_every=10**9)
            train_member([data[i] for i in ids], out / f"member_{k}", cfg, progress=False)
    (out / "manifest.json").write_text(json.dumps(
        {"model": ModelConfig().to_dict(), "profile": f"diagnostic ({steps} steps per member)",
         "variant": variant, "members": [{"dir": f"member_{k}"} for k in range(3)],
         "train_time_s": round(time.perf_counter() - t0, 1), **extra}, indent=1))
    print(f"{variant}: trained in {time.perf_counter() - t0:.0f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--dir", type=Path, default=REPO_ROOT / "work" / "auroc")
    args = ap.parse_args()
    dirs = {v: args.dir / f"ens_{v}_{args.steps}" for v in ("wta", "base", "posw", "posw_wide", "posw_xwide")}
    for v, d in dirs.items():
        train_variant(v, d, args.steps)
    t = time.perf_counter()
    test = maps_for("test").maps
    snaps = quality.test_snapshots(test, evaluation.load_eval_starts(test), n_starts=3)
    preds = {"committed (1600 steps)": EnsemblePredictor(DEFAULT_WEIGHTS, threads=2)}
    preds.update({f"{v} ({args.steps} steps)": EnsemblePredictor(d, threads=2) for v, d in dirs.items()})
    q = quality.evaluate_quality(test, snaps, preds)
    q = q[q["method"].isin(list(preds))]
    out = REPO_ROOT / "results" / "predictor"
    q.to_csv(out / "auroc_train_variants.csv", index=False)
    by_level = q.pivot_table(index="method", columns="level", values=["iou", "auroc"], aggfunc="mean",
                             sort=False)
    by_level.columns = [f"{a} {b:.0%}" for a, b in by_level.columns]
    means = q.groupby("method", sort=False)[["iou", "auroc", "auroc_tol"]].mean()
    times = {k: json.loads((d / "manifest.json").read_text()) for k, d in dirs.items()}
    (out / "auroc_train_variants.md").write_text(
        f"Command: `python tools/auroc_train_variants.py --steps {args.steps}` (2-core CPU; scoring "
        f"{time.perf_counter() - t:.0f} s). Variance AUROC for the cells where the binarised mean is "
        f"wrong and mean-prediction IoU, {len(snaps)} test snapshots; see the tool's docstring for "
        "the variants.\n\n" + df_to_markdown(by_level) + "\n\nMeans over snapshots "
        "(`auroc_tol`: errors within the metric's 50 cm forgiven):\n\n" + df_to_markdown(means)
        + "\n\nTraining time per ensemble (3 members): "
        + ", ".join(f"{k} {m['train_time_s']:.0f} s" for k, m in times.items())
        + (f"; crops won per wta member {times['wta']['crops_won_per_member']}" if "wta" in times else "")
        + ".\n")
    print((out / "auroc_train_variants.md").read_text())


if __name__ == "__main__":
    main()
