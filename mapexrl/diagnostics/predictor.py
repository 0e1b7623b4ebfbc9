"""Where the ensemble is wrong and whether its uncertainty says so (the AUROC reports of
``results/predictor/``), and the ensemble on its training maps against the test maps
(``results/diagnostics/predictor_train_vs_test``).

Every function scores the test snapshots of :func:`mapexrl.prediction.quality.test_snapshots`
(unknown cells of the building); "wrong" is the binarised mean (>= the ensemble's wall threshold) differing from the truth.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.ndimage as ndi
import torch
import torch.nn.functional as F

from ..artifacts import held_out_dir
from ..grid import UNKNOWN
from ..maps import building_of
from ..prediction import quality
from ..prediction.data import DataConfig, coarse_input, to_fine
from ..prediction.ensemble import EnsemblePredictor, member_datasets, member_map_ids
from ..prediction.model import MapUNet, ModelConfig
from ..prediction.sets import PREDICTOR_GENERATED_SEEDS
from ..prediction.train import CropSampler, TrainConfig, train_member
from ..predictors import copy_known
from ..starts import load_eval_starts


def error_profile(maps_, snaps, ensemble) -> pd.DataFrame:
    """Per coverage level (and ``all``): error rate of the binarised mean, shares of true and
    predicted walls, share of errors that are missed walls, and the AUROC for "wrong" of the
    variance (the bar), of the mean itself and of the distance to the nearest known cell."""
    by_id = {m.map_id: m for m in maps_}
    rows = []
    for s in snaps:
        m, obs = by_id[s["map"]], s["observed"]
        unknown = (obs == UNKNOWN) & m.building_mask
        mean, var = ensemble.predict(obs)
        walls = ensemble.walls(mean)
        wrong = (walls != m.ground_truth)[unknown]
        truth = m.ground_truth[unknown]
        dist = ndi.distance_transform_edt(obs == UNKNOWN)[unknown]
        rows.append({"level": s["level"], "error rate": wrong.mean(), "true walls": truth.mean(),
                     "predicted walls": walls[unknown].mean(),
                     "missed walls / errors": (wrong & truth).sum() / max(wrong.sum(), 1),
                     "AUROC variance": quality.auroc(var[unknown], wrong),
                     "AUROC mean p": quality.auroc(mean[unknown], wrong),
                     "AUROC distance to known": quality.auroc(dist, wrong)})
    df = pd.DataFrame(rows)
    return pd.concat([df.groupby("level").mean(), df.drop(columns="level").mean().to_frame("all").T])


def _binned_rate(key: np.ndarray, wrong: np.ndarray) -> np.ndarray:
    """Per cell, the error rate of all cells that share its bin ``key`` (fitted in-sample)."""
    return pd.Series(wrong.astype(float)).groupby(key).transform("mean").to_numpy()


def _quantile_bin(x: np.ndarray, n: int) -> np.ndarray:
    return np.digitize(x, np.quantile(x, np.linspace(0, 1, n + 1)[1:-1]))


def score_aurocs(maps_, snaps, ensemble: EnsemblePredictor) -> pd.DataFrame:
    """AUROC for "wrong" of scores built from the committed ensemble's outputs, by coverage
    level (columns) and ``all``: ``var`` (the bar), smoothings of it on the 0.2 m grid (3 x 3
    maximum, Gaussian of 1 cell), the variance of the members' logits, the mean, p(1 - p);
    ``best f(mean, var)`` / ``best f(mean)``, optimistic ceilings for any score of the mean and
    variance (the in-sample error rate of the cell's quantile bin, 40 x 40 / 200 bins); and the
    variance with "wrong" judged at the predictor's 0.2 m resolution
    (:func:`mapexrl.prediction.quality.coarse_oracle`)."""
    by_id = {m.map_id: m for m in maps_}
    rows, cells = [], []
    for s in snaps:
        m, obs = by_id[s["map"]], s["observed"]
        P = ensemble.coarse_probabilities(obs).numpy().astype(np.float64)
        mean, var = P.mean(0), P.var(0)
        q = np.clip(P, 1e-4, 1 - 1e-4)
        scores = {"var": var, "var, 3x3 max": ndi.maximum_filter(var, 3),
                  "var, Gaussian 1 cell": ndi.gaussian_filter(var, 1),
                  "logit var": np.log(q / (1 - q)).var(0), "mean p": mean, "p(1 - p)": mean * (1 - mean)}
        unknown = (obs == UNKNOWN) & m.building_mask
        walls = ensemble.walls(to_fine(mean, m.shape))
        wrong = (walls != m.ground_truth)[unknown]
        row = {"level": s["level"]}
        row.update({k: quality.auroc(to_fine(v, m.shape)[unknown], wrong) for k, v in scores.items()})
        row["var, wrong at 0.2 m"] = quality.auroc(to_fine(var, m.shape)[unknown],
                                                   (walls != quality.coarse_oracle(m))[unknown])
        rows.append(row)
        cells.append((to_fine(mean, m.shape)[unknown], to_fine(var, m.shape)[unknown], wrong))
    mb, vb, wb = (np.concatenate(c) for c in zip(*cells))
    rate_mean = _binned_rate(_quantile_bin(mb, 200), wb)
    rate = _binned_rate(_quantile_bin(mb, 40) * 100 + _quantile_bin(vb, 40), wb)
    off = 0
    for row, (mm, _, ww) in zip(rows, cells):
        sl = slice(off, off + len(mm))
        row["best f(mean)"] = quality.auroc(rate_mean[sl], ww)
        row["best f(mean, var)"] = quality.auroc(rate[sl], ww)
        off += len(mm)
    df = pd.DataFrame(rows)
    table = df.groupby("level").mean().T
    table.columns = [f"{c:.0%}" for c in table.columns]
    table["all"] = df.drop(columns="level").mean()
    return table


class FlippedMembers(EnsemblePredictor):
    """The committed ensemble with member k seeing the map under flip k (identity, left-right,
    up-down): members decorrelated at no extra cost."""

    FLIPS = (lambda x: x, lambda x: torch.flip(x, (-1,)), lambda x: torch.flip(x, (-2,)))

    @torch.inference_mode()
    def coarse_probabilities(self, observed):
        c = coarse_input(observed)
        h, w = c.shape[1:]
        x = np.zeros((1, 2, h + (-h) % 8, w + (-w) % 8), np.float32)
        x[0, 1] = 1.0
        x[0, :, :h, :w] = c / 4.0
        x = torch.from_numpy(x).to(self.device, self.dtype).contiguous(memory_format=torch.channels_last)
        outs = []
        for k, net in enumerate(self.members):
            t = self.FLIPS[k % 3]
            y = net(t(x).contiguous(memory_format=torch.channels_last)).float()
            outs.append(t(torch.sigmoid(y))[0, :, :h, :w])
        return torch.cat(outs)


class BernoulliVariance(EnsemblePredictor):
    """The committed ensemble's mean with p(1 - p) as its uncertainty."""

    def predict(self, observed):
        mean, _ = super().predict(observed)
        var = mean * (1 - mean)
        copy_known(observed, mean, var)
        return mean, var


def uncertainty_variants(maps_, snaps) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The quality table (AUROC columns) and the means over snapshots of the committed ensemble
    (``base``), :class:`FlippedMembers` (``diverse``) and :class:`BernoulliVariance` (``p1p``)."""
    q = quality.evaluate_quality(maps_, snaps, {"base": EnsemblePredictor(),
                                                "diverse": FlippedMembers(), "p1p": BernoulliVariance()})
    table = quality.quality_table(q)
    table = table[[c for c in table.columns if "AUROC" in c or c in ("base", "diverse")]]
    return table, q.groupby("method")[["iou", "auroc", "auroc_tol"]].mean()


# --- differently trained ensembles ------------------------------------------------------------
#: pos_weight of each member of the variants (``wta``: 2 for all, trained jointly)
POS_WEIGHTS = {"base": (2.0, 2.0, 2.0), "posw": (1.0, 2.0, 5.0), "posw_wide": (0.5, 2.0, 8.0),
               "posw_xwide": (0.25, 2.0, 16.0)}
TRAIN_VARIANTS = ("wta", *POS_WEIGHTS)


def _train_wta(data, member_ids, out: Path, steps: int, eps: float = 0.1, seed: int = 0,
               batch: int = 16, lr: float = 2e-3) -> dict:
    """Relaxed winner-takes-all (stochastic multiple-choice learning): per crop, among the members
    whose subset holds the crop's map, the one with the lowest loss gets weight 1 - eps, the
    others eps; members specialise on different hypotheses."""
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
        per = torch.stack([  # per crop and member: the masked BCE of that crop alone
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


def train_variant(variant: str, out: Path, steps: int = 500) -> Path:
    """Train (once: a folder with a manifest is kept) a 3-member variant ensemble of
    :data:`TRAIN_VARIANTS` at ``steps`` per member (the committed: 1600), the members' map
    subsets as in :mod:`mapexrl.prediction.sets`; about 12 min on 2 cores."""
    out = Path(out)
    if (out / "manifest.json").exists():
        return out
    data, sets, _ = member_datasets(DataConfig(seed=0), PREDICTOR_GENERATED_SEEDS, progress=False)
    member_ids = [member_map_ids(st) for st in sets]
    t0 = time.perf_counter()
    extra = {}
    if variant == "wta":
        extra = _train_wta(data, member_ids, out, steps)
    else:
        for k, ids in enumerate(member_ids):
            cfg = TrainConfig(steps=steps, seed=k, pos_weight=POS_WEIGHTS[variant][k],
                              checkpoint_every=10**9)
            train_member([data[i] for i in ids], out / f"member_{k}", cfg, progress=False)
    (out / "manifest.json").write_text(json.dumps(
        {"model": ModelConfig().to_dict(), "profile": f"diagnostic ({steps} steps per member)",
         "variant": variant, "members": [{"dir": f"member_{k}"} for k in range(3)],
         "train_time_s": round(time.perf_counter() - t0, 1), **extra}, indent=1))
    return out


def train_variant_quality(maps_, snaps, folders: dict[str, Path], committed: EnsemblePredictor):
    """Quality rows of the committed ensemble and the trained variants (``folders``: name ->
    weights folder), by-level table (IoU and AUROC) and means over snapshots."""
    preds = {"committed (1600 steps)": committed}
    preds.update({name: EnsemblePredictor(d, threads=2) for name, d in folders.items()})
    q = quality.evaluate_quality(maps_, snaps, preds)
    q = q[q["method"].isin(list(preds))]
    by_level = q.pivot_table(index="method", columns="level", values=["iou", "auroc"],
                             aggfunc="mean", sort=False)
    by_level.columns = [f"{a} {b:.0%}" for a, b in by_level.columns]
    return q, by_level, q.groupby("method", sort=False)[["iou", "auroc", "auroc_tol"]].mean()


# --- training maps versus test maps -----------------------------------------------------------
def train_vs_test(splits: dict[str, list], ensemble: EnsemblePredictor, building: str = "50052748",
                  n_starts: int = 3, snapshots: dict | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The quality protocol on the test and the training maps; on the training floors of
    ``building`` also the ensemble that never saw it. ``snapshots``: split -> snapshots already
    taken (else taken here). Returns the quality rows and the table of IoU gain over the observed
    map per coverage level, with the variance AUROC."""
    rows = []
    for split, ms in splits.items():
        snaps = (snapshots or {}).get(split) or quality.test_snapshots(ms, load_eval_starts(ms),
                                                                       n_starts=n_starts)
        q = quality.evaluate_quality(ms, snaps, {"ensemble": ensemble}).assign(split=split)
        held = [m for m in ms if building_of(m.map_id) == building]
        if split == "train" and held:
            hs = [s for s in snaps if building_of(s["map"]) == building]
            qh = quality.evaluate_quality(held, hs, {"ensemble_held_out": EnsemblePredictor(
                held_out_dir(building))})
            label = f"train, building {building}"
            qh = qh[qh["method"] == "ensemble_held_out"].assign(split=label)
            q = pd.concat([q, qh, q[q["map"].map(building_of) == building].assign(split=label)])
        rows.append(q)
    q = pd.concat(rows, ignore_index=True)
    obs = q[q["method"] == "observed"].groupby(["split", "level"])["iou"].mean()
    pred = q[q["method"].str.startswith("ensemble")]
    gain = pred.groupby(["split", "method", "level"]).agg(
        iou=("iou", "mean"), auroc=("auroc", "mean"), n=("iou", "size")).reset_index()
    gain["gain_over_observed"] = [r.iou - obs[(r.split, r.level)] for r in gain.itertuples()]
    table = gain.pivot_table(index=["split", "method"], columns="level",
                             values="gain_over_observed", sort=False)
    table.columns = [f"IoU gain @ {int(c * 100)} %" for c in table.columns]
    table["AUROC"] = gain.groupby(["split", "method"], sort=False)["auroc"].mean()
    table["snapshots"] = gain.groupby(["split", "method"], sort=False)["n"].sum()
    return q, table.reset_index()
