"""Pretraining of the building-scale predictor on generated floor plans, exploration made on the fly.

The trunk (:class:`.ffc.FFCUNet`) never sees a KTH map: every crop comes from a generated floor
plan (:mod:`mapexrl.generator`, seeds from :data:`PRETRAIN_SEEDS`, disjoint from every seed used
for evaluation, stand-ins or the older predictor's training plans). A pool of plans is kept in
memory; after every step a few plans are replaced by new ones, so a long run sees thousands.

An exploration snapshot is made by simulating a cheap explorer with the real LiDAR
(:class:`mapexrl.lidar.Lidar`, 2500 beams, 20 m, on the 0.1 m simulator grid): from a random start
in the traversable region the robot follows the minimum-cost paths (:mod:`mapexrl.planning`, on the
ground truth) to 1-6 random goals within a random geodesic radius, scanning every 1.5-3 m; the
observed map is taken at a few points along the way, so one trajectory gives snapshots at several
coverages. Crops of ``crop`` predictor cells (0.2 m; 256 = 51.2 m) are centred on a random
building cell or on a random observed free cell; a small plan fits whole inside one crop.

Loss on the unknown cells of the building: binary cross-entropy with ``pos_weight`` on walls plus
``sharpen`` x the mean binary entropy of the prediction, which makes the network commit: where it
cannot tell, free space comes out free rather than at the wall prior.

Resumable: a checkpoint (weights, optimiser, schedule, random states, the pool's seeds) is written
every ``checkpoint_every`` steps and every ``checkpoint_minutes``; a rerun continues from it and
gives the same weights as an uninterrupted run (same thread count).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from ..progress import tqdm

from ..config import REPO_ROOT
from ..grid import FREE, OCCUPIED, new_observed_map
from ..lidar import Lidar
from ..maps import Map, traversable_region
from ..planning import cost_map, distance_field
from ..sources import generated_map
from .data import coarse_input, coarse_target
from .ffc import FFCConfig, FFCUNet
from .model import n_parameters

#: generated plans for pretraining: far from the stand-ins (0..9, 10 000..10 004) and from the
#: older predictor's plans (50 000..50 023)
PRETRAIN_SEEDS_START = 1_000_000
DEFAULT_TRUNK = REPO_ROOT / "weights" / "predictor_ffc" / "trunk"


@dataclass(frozen=True)
class PretrainConfig:
    steps: int = 1200
    batch_size: int = 16
    crop: int = 256
    """Crop side in predictor cells (0.2 m): 51.2 m."""
    lr: float = 1.5e-3
    weight_decay: float = 1e-4
    pos_weight: float = 1.0
    sharpen: float = 0.05
    """Weight of the mean binary entropy of the prediction on the loss cells."""
    pool_size: int = 48
    """Generated plans held in memory."""
    replace_per_step: int = 1
    """Plans of the pool replaced by new ones after each step."""
    snapshots_per_trajectory: int = 3
    seed: int = 0
    threads: int = 2
    log_every: int = 10
    checkpoint_every: int = 50
    checkpoint_minutes: float = 5.0
    init_from: str | None = None
    """A finished trunk's folder (its ``weights.pt`` and ``trunk.json``) to start from instead of
    random weights: a continuation run, which should use another ``seed`` so that its generated
    plans are new ones (the seed sets the first plan's seed)."""


PROFILES = {
    "quick": PretrainConfig(steps=4, batch_size=2, crop=64, pool_size=2, checkpoint_every=2,
                            log_every=1),
    "paper": PretrainConfig(),
}


def _ground_truth_observed(m: Map) -> np.ndarray:
    obs = np.full(m.shape, FREE, np.float32)
    obs[m.ground_truth] = OCCUPIED
    return obs


class PlanEntry:
    """One floor plan with what the explorer needs, computed once: a generated plan by its seed,
    or any :class:`~mapexrl.maps.Map` (the KTH training maps when fine-tuning)."""

    def __init__(self, seed: int | None = None, m: Map | None = None):
        if (seed is None) == (m is None):
            raise ValueError("PlanEntry needs a generated plan's seed or a map, not both")
        self.seed = seed
        self.map = generated_map(seed) if m is None else m
        self.trav = np.argwhere(traversable_region(self.map))
        self.cost = cost_map(_ground_truth_observed(self.map))
        self.target, self.mask = coarse_target(self.map)
        self.building = np.argwhere(self.mask > 0)
        self.lidar = Lidar(self.map.shape)


def explore_snapshots(entry: PlanEntry, rng: np.random.Generator, n_snapshots: int
                      ) -> list[np.ndarray]:
    """Observed maps (uint8 [2, h, w] predictor-grid inputs) along one simulated trajectory."""
    m = entry.map
    start = entry.trav[rng.integers(len(entry.trav))]
    field = distance_field(entry.cost, start)
    length = field.path_lengths(entry.trav)
    reach = entry.trav[np.isfinite(length)]
    lengths = length[np.isfinite(length)]
    radius = rng.uniform(50.0, max(60.0, float(lengths.max()))) if len(lengths) else 0.0
    near = reach[lengths <= radius]
    poses = [start]
    every = int(rng.integers(15, 31))
    for _ in range(int(rng.integers(1, 7))):
        if not len(near):
            break
        path = field.path_to(near[rng.integers(len(near))])
        if path is not None and len(path) > 1:
            poses.extend(path[every::every])
    observed = new_observed_map(m.shape)
    cuts = np.sort(rng.integers(1, len(poses) + 1, size=n_snapshots))
    out, k = [], 0
    for i, pose in enumerate(poses):
        entry.lidar.scan(m.ground_truth, observed, pose)
        while k < len(cuts) and cuts[k] == i + 1:
            out.append(coarse_input(observed))
            k += 1
    return out


class GeneratedCrops:
    """Random augmented crops of exploration snapshots of a changing pool of generated plans."""

    def __init__(self, cfg, rng: np.random.Generator, state: dict | None = None):
        """``cfg``: crop, pool_size, replace_per_step, snapshots_per_trajectory and seed (a
        :class:`PretrainConfig` or a fine-tuning config); ``state``: from :meth:`state`."""
        self.cfg = cfg
        self.rng = rng
        if state is None:
            self.next_seed = PRETRAIN_SEEDS_START + cfg.seed * 10_000_000
            pool_seeds = list(range(self.next_seed, self.next_seed + cfg.pool_size))
            self.next_seed += cfg.pool_size
            self.plans_seen = cfg.pool_size
        else:
            self.next_seed, pool_seeds = state["next_seed"], state["pool_seeds"]
            self.plans_seen = state["plans_seen"]
        self.pool = [PlanEntry(s) for s in pool_seeds]

    def state(self) -> dict:
        return {"next_seed": self.next_seed, "pool_seeds": [e.seed for e in self.pool],
                "plans_seen": self.plans_seen}

    def refresh(self) -> None:
        for _ in range(self.cfg.replace_per_step):
            i = int(self.rng.integers(len(self.pool)))
            self.pool[i] = PlanEntry(self.next_seed)
            self.next_seed += 1
            self.plans_seen += 1

    def sample(self, batch: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        c = self.cfg.crop
        x = np.zeros((batch, 2, c, c), np.float32)
        x[:, 1] = 1.0
        y = np.zeros((batch, 1, c, c), np.float32)
        w = np.zeros((batch, 1, c, c), np.float32)
        b = 0
        while b < batch:
            entry = self.pool[int(self.rng.integers(len(self.pool)))]
            for snap in explore_snapshots(entry, self.rng, self.cfg.snapshots_per_trajectory):
                if b == batch:
                    break
                centres = entry.building
                if self.rng.random() < 0.5:
                    seen = np.argwhere((snap[1] == 0) & (entry.mask > 0))
                    centres = seen if len(seen) else centres
                r, cc = centres[self.rng.integers(len(centres))]
                put_crop(x[b], y[b], w[b], snap, entry.target, entry.mask, r, cc, self.rng)
                b += 1
        return torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(w)


def put_crop(x, y, w, inp, target, mask, r: int, c: int, rng: np.random.Generator) -> None:
    """Write the crop of side ``x.shape[-1]`` centred on (r, c) into x [2, C, C] (unknown-padded),
    y [1, C, C] and w [1, C, C] (unknown building cells), then rotate/flip all three at random."""
    C = x.shape[-1]
    r0, c0 = int(r) - C // 2, int(c) - C // 2
    h, wd = target.shape
    rs, re = max(r0, 0), min(r0 + C, h)
    cs, ce = max(c0, 0), min(c0 + C, wd)
    sl = (slice(rs - r0, re - r0), slice(cs - c0, ce - c0))
    part = inp[:, rs:re, cs:ce].astype(np.float32) / 4.0
    x[:, sl[0], sl[1]] = part
    y[0, sl[0], sl[1]] = target[rs:re, cs:ce]
    w[0, sl[0], sl[1]] = (mask[rs:re, cs:ce] > 0) & (part[1] > 0)
    k = int(rng.integers(4))
    flip = bool(rng.integers(2))
    for arr in (x, y, w):
        a = np.rot90(arr, k, axes=(1, 2))
        arr[...] = a[:, :, ::-1] if flip else a


def committed_loss(logits, target, weight, pos_weight: float, sharpen: float) -> torch.Tensor:
    """BCE (pos_weight on walls) + sharpen x binary entropy, averaged over the weighted cells."""
    bce = F.binary_cross_entropy_with_logits(logits, target, weight=weight,
                                             pos_weight=torch.tensor(pos_weight), reduction="sum")
    total = bce
    if sharpen:
        # entropy of Bernoulli(sigmoid(z)) written stably: softplus(z) - z * sigmoid(z)
        ent = F.softplus(logits) - logits * torch.sigmoid(logits)
        total = total + sharpen * (ent * weight).sum()
    return total / weight.sum().clamp_min(1.0)


def train_resumable(out_dir: str | Path, make_model, cfg, make_source, desc: str,
                    meta_file: str, meta: dict, progress: bool = True,
                    max_minutes: float | None = None, stop_after_steps: int | None = None
                    ) -> Path | None:
    """The training loop shared by the trunk's pretraining and the members' fine-tuning.

    ``make_model()`` builds the network after the seeding (its initial weights, or the trunk's
    for fine-tuning); ``cfg`` carries steps, batch_size, lr, weight_decay, pos_weight, sharpen, seed, threads,
    log_every, checkpoint_every and checkpoint_minutes; ``make_source(rng, state)`` builds the
    crop source (``sample``, ``refresh``, ``state``, ``plans_seen``), from a checkpoint's state
    when resuming. Writes ``weights.pt``, ``train_log.csv`` and ``meta_file`` into ``out_dir``.
    ``max_minutes`` / ``stop_after_steps`` end this invocation early (after a checkpoint), so a
    long run is split into runs of bounded length: it then returns None, and a later call
    continues where it stopped. Returns the weights path once the last step is done."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    weights = out / "weights.pt"
    if weights.exists() and (out / meta_file).exists():
        return weights
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng([cfg.seed, 7])
    model = make_model().to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.steps,
                                                pct_start=0.05)
    ckpt = out / "checkpoint.pt"
    portable = out / PORTABLE_CHECKPOINT
    log_path = out / "train_log.csv"
    step, elapsed_before, source_state = 0, 0.0, None
    if ckpt.exists() or portable.exists():
        state = torch.load(ckpt if ckpt.exists() else portable, weights_only=False)
        if not ckpt.exists():
            state["opt"] = _widen(state["opt"])
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        torch.set_rng_state(state["torch_rng"])
        rng.bit_generator.state = state["np_rng"]
        step, elapsed_before, source_state = state["step"], state["elapsed_s"], state["crops"]
        if log_path.exists():   # rows logged after the checkpoint are done again: drop them
            rows = log_path.read_text().splitlines(keepends=True)
            log_path.write_text("".join(rows[:1] + [r for r in rows[1:]
                                                    if int(r.split(",", 1)[0]) <= step]))
    elif log_path.exists():
        log_path.unlink()
    source = make_source(rng, source_state)

    def save_checkpoint():
        tmp = ckpt.with_suffix(".tmp")
        torch.save({"model": model.state_dict(), "opt": opt.state_dict(),
                    "sched": sched.state_dict(), "torch_rng": torch.get_rng_state(),
                    "np_rng": rng.bit_generator.state, "step": step,
                    "elapsed_s": elapsed_before + time.perf_counter() - t_start,
                    "crops": source.state()}, tmp)
        os.replace(tmp, ckpt)

    bar = tqdm(total=cfg.steps, initial=step, desc=desc, disable=not progress, unit="step")
    t_start = last_ckpt = time.perf_counter()
    data_s = 0.0
    running = []
    model.train()
    with open(log_path, "a", newline="") as f:
        writer = csv.writer(f)
        if step == 0:
            writer.writerow(["step", "loss", "lr", "elapsed_s", "data_s", "plans_seen"])
        while step < cfg.steps:
            t0 = time.perf_counter()
            x, y, w = source.sample(cfg.batch_size)
            source.refresh()
            data_s += time.perf_counter() - t0
            loss = committed_loss(model(x.contiguous(memory_format=torch.channels_last)), y, w,
                                  cfg.pos_weight, cfg.sharpen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            running.append(loss.item())
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                writer.writerow([step, float(np.mean(running)), sched.get_last_lr()[0],
                                 round(elapsed_before + time.perf_counter() - t_start, 1),
                                 round(data_s, 1), source.plans_seen])
                f.flush()
                bar.set_postfix(loss=f"{np.mean(running):.4f}", plans=source.plans_seen)
                running = []
            stop = step < cfg.steps and (
                (stop_after_steps is not None and step >= stop_after_steps) or
                (max_minutes is not None and time.perf_counter() - t_start > 60 * max_minutes))
            if step < cfg.steps and (stop or step % cfg.checkpoint_every == 0 or
                                     time.perf_counter() - last_ckpt > 60 * cfg.checkpoint_minutes):
                save_checkpoint()
                last_ckpt = time.perf_counter()
            if stop:
                bar.close()
                return None
    bar.close()
    tmp = weights.with_suffix(".tmp")
    torch.save(model.state_dict(), tmp)
    os.replace(tmp, weights)
    meta = {**meta, "config": asdict(cfg), "n_parameters": n_parameters(model),
            "plans_seen": source.plans_seen, "crops_seen": cfg.steps * cfg.batch_size,
            "train_time_s": round(elapsed_before + time.perf_counter() - t_start, 1)}
    (out / meta_file).write_text(json.dumps(meta, indent=1))
    for path in (ckpt, portable):
        if path.exists():
            path.unlink()
    return weights


#: the committable form of a checkpoint (optimiser moments in bfloat16, about half the size)
PORTABLE_CHECKPOINT = "resume.pt"


def _narrow(opt_state: dict) -> dict:
    return {**opt_state, "state": {k: {n: (t.to(torch.bfloat16) if torch.is_tensor(t) and
                                           t.is_floating_point() and t.dim() else t)
                                       for n, t in v.items()}
                                   for k, v in opt_state["state"].items()}}


def _widen(opt_state: dict) -> dict:
    return {**opt_state, "state": {k: {n: (t.float() if torch.is_tensor(t) and
                                           t.dtype == torch.bfloat16 else t)
                                       for n, t in v.items()}
                                   for k, v in opt_state["state"].items()}}


def export_portable_checkpoint(out_dir: str | Path) -> Path:
    """Write ``resume.pt`` from the run's ``checkpoint.pt``: the same state with the optimiser's
    moments in bfloat16, small enough to commit so that a fresh clone continues the run (a
    resume from it is close to, not bit-identical with, an uninterrupted run)."""
    out = Path(out_dir)
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    state["opt"] = _narrow(state["opt"])
    tmp = out / (PORTABLE_CHECKPOINT + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, out / PORTABLE_CHECKPOINT)
    return out / PORTABLE_CHECKPOINT


def read_trunk_meta(trunk_dir: str | Path) -> dict:
    """A finished trunk's ``trunk.json``; a clear error where the folder holds none."""
    path = Path(trunk_dir) / "trunk.json"
    if not path.exists() or not (Path(trunk_dir) / "weights.pt").exists():
        raise FileNotFoundError(f"{trunk_dir}: no finished pretrained trunk (weights.pt and "
                                "trunk.json); run python -m mapexrl.prediction.pretrain first")
    return json.loads(path.read_text())


def trunk_model(trunk_dir: str | Path, model_cfg: FFCConfig):
    """A builder of the network with a finished trunk's weights (for a continuation run or a
    member's fine-tuning); a clear error where the trunk's architecture is not ``model_cfg``."""
    trunk_dir = Path(trunk_dir)
    saved = read_trunk_meta(trunk_dir).get("model")
    if saved is not None and saved != json.loads(json.dumps(model_cfg.to_dict())):
        raise ValueError(f"{trunk_dir}: the trunk's architecture {saved} is not the requested "
                         f"{model_cfg.to_dict()}")

    def make():
        net = FFCUNet(model_cfg)
        net.load_state_dict(torch.load(trunk_dir / "weights.pt", map_location="cpu",
                                       weights_only=True))
        return net
    return make


def pretrain_trunk(out_dir: str | Path = DEFAULT_TRUNK, cfg: PretrainConfig = PretrainConfig(),
                   model_cfg: FFCConfig = FFCConfig(), progress: bool = True,
                   max_minutes: float | None = None, stop_after_steps: int | None = None
                   ) -> Path | None:
    """Pretrain the trunk on generated plans into ``out_dir`` (weights.pt, train_log.csv,
    trunk.json); resumable, see :func:`train_resumable`. With ``cfg.init_from`` it continues a
    finished trunk (whose record goes into ``trunk.json`` under ``init_from``, with the crops,
    plans and time summed over the chain in ``total``)."""
    meta: dict = {"model": model_cfg.to_dict()}
    make = lambda: FFCUNet(model_cfg)  # noqa: E731
    if cfg.init_from is not None:
        if Path(cfg.init_from).resolve() == Path(out_dir).resolve():
            raise ValueError(f"--init-from {cfg.init_from} is the output folder: continue into "
                             "a new folder")
        before = read_trunk_meta(cfg.init_from)
        make = trunk_model(cfg.init_from, model_cfg)
        meta["init_from"] = {k: before.get(k) for k in ("plans_seen", "crops_seen", "train_time_s",
                                                        "config", "total")}
    out = train_resumable(out_dir, make, cfg, lambda rng, state: GeneratedCrops(cfg, rng, state),
                          "pretrain trunk", "trunk.json", meta, progress, max_minutes,
                          stop_after_steps)
    if out is not None and cfg.init_from is not None:
        path = Path(out_dir) / "trunk.json"
        done = json.loads(path.read_text())
        if "total" not in done:
            prev = done["init_from"].get("total") or done["init_from"]
            done["total"] = {k: prev[k] + done[k] for k in ("plans_seen", "crops_seen",
                                                               "train_time_s")}
            path.write_text(json.dumps(done, indent=1))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mapexrl.prediction.pretrain",
                                description="Pretrain the FFC predictor trunk on generated plans "
                                            "(resumable: rerun to continue).")
    p.add_argument("--out", default=str(DEFAULT_TRUNK))
    p.add_argument("--profile", choices=sorted(PROFILES), default="paper")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--init-from", default=None,
                   help="a finished trunk's folder to continue from (use a new --seed and --out)")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed; it also picks the generated plans (seed s starts at plan "
                        f"{PRETRAIN_SEEDS_START} + s * 10 000 000)")
    p.add_argument("--lr", type=float, default=None, help="peak learning rate")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop (after a checkpoint) once this invocation has run this long")
    p.add_argument("--export", action="store_true",
                   help="only write the committable resume.pt from the run's checkpoint.pt")
    a = p.parse_args(argv)
    if a.export:
        print(export_portable_checkpoint(a.out))
        return 0
    cfg = PROFILES[a.profile]
    if a.steps is not None:
        cfg = replace(cfg, steps=a.steps)
    for key in ("threads", "init_from", "seed", "lr"):
        if getattr(a, key) is not None:
            cfg = replace(cfg, **{key: getattr(a, key)})
    done = pretrain_trunk(a.out, cfg, max_minutes=a.max_minutes)
    print(f"finished: {done}" if done else f"stopped after {a.max_minutes} min; rerun to continue")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
