"""Training of the predictor members (CPU by default), with progress bars, CSV logs, checkpoints.

A member is trained on random crops of the snapshots of its maps: a crop is centred on a random
building cell of a random snapshot (maps drawn uniformly), rotated by a random multiple of 90
degrees and flipped at random. The loss is a binary cross-entropy with ``pos_weight`` on walls,
taken on the unknown cells of the building (known cells are copied through at prediction time).
Seeding is done once per member (torch and NumPy); the same seed and thread count give the same
weights on the CPU. Checkpoints (weights, optimiser, random states, step) are written every
``checkpoint_every`` steps; a rerun resumes from the last one.
"""
from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from .data import MapSnapshots
from .model import MapUNet, ModelConfig, n_parameters
from ..progress import tqdm


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 1600
    batch_size: int = 16
    crop: int = 128
    """Crop size in predictor cells (0.2 m): 25.6 m."""
    lr: float = 2e-3
    weight_decay: float = 1e-4
    pos_weight: float = 2.0
    seed: int = 0
    threads: int = 2
    log_every: int = 20
    checkpoint_every: int = 100


PROFILES = {
    "quick": TrainConfig(steps=24, batch_size=8, checkpoint_every=12, log_every=4),
    "paper": TrainConfig(),
}


class CropSampler:
    """Random augmented crops from a list of map snapshots."""

    def __init__(self, data: Sequence[MapSnapshots], crop: int, rng: np.random.Generator):
        self.data = [d for d in data if len(d.inputs)]
        if not self.data:
            raise ValueError("no snapshots to train on")
        self.crop = crop
        self.rng = rng
        self.cells = [np.argwhere(d.mask > 0) for d in self.data]

    def sample(self, batch: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        c = self.crop
        x = np.zeros((batch, 2, c, c), np.float32)
        x[:, 1] = 1.0
        y = np.zeros((batch, 1, c, c), np.float32)
        w = np.zeros((batch, 1, c, c), np.float32)
        for b in range(batch):
            i = int(self.rng.integers(len(self.data)))
            d = self.data[i]
            s = int(self.rng.integers(len(d.inputs)))
            r, cc = self.cells[i][self.rng.integers(len(self.cells[i]))]
            r0, c0 = r - c // 2, cc - c // 2
            h, wd = d.target.shape
            rs, re = max(r0, 0), min(r0 + c, h)
            cs, ce = max(c0, 0), min(c0 + c, wd)
            sl = (slice(rs - r0, re - r0), slice(cs - c0, ce - c0))
            inp = d.inputs[s][:, rs:re, cs:ce].astype(np.float32) / 4.0
            x[b, :, sl[0], sl[1]] = inp
            y[b, 0, sl[0], sl[1]] = d.target[rs:re, cs:ce]
            w[b, 0, sl[0], sl[1]] = (d.mask[rs:re, cs:ce] > 0) & (inp[1] > 0)
            k = int(self.rng.integers(4))
            flip = bool(self.rng.integers(2))
            for arr in (x, y, w):
                a = np.rot90(arr[b], k, axes=(1, 2))
                arr[b] = a[:, :, ::-1] if flip else a
        return torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(w)


def truncate_log(path: Path, step: int) -> None:
    """Drop the rows of a training log past ``step`` (logged after the checkpoint a run resumes
    from, so that they are not written twice)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= step]
    if len(keep) < len(rows):
        tmp = path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            csv.writer(f).writerows(keep)
        os.replace(tmp, path)


def masked_bce(logits, target, weight, pos_weight: float) -> torch.Tensor:
    loss = F.binary_cross_entropy_with_logits(
        logits, target, weight=weight, pos_weight=torch.tensor(pos_weight), reduction="sum")
    return loss / weight.sum().clamp_min(1.0)


def train_member(data: Sequence[MapSnapshots], out_dir: str | Path, cfg: TrainConfig = TrainConfig(),
                 model_cfg: ModelConfig = ModelConfig(), progress: bool = True,
                 desc: str = "member", extra: dict | None = None) -> Path:
    """Train one member into ``out_dir`` (weights.pt, train_log.csv, member.json); resumable."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    weights = out / "weights.pt"
    if weights.exists() and (out / "member.json").exists():
        return weights
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = MapUNet(model_cfg).to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.steps,
                                                pct_start=0.1)
    sampler = CropSampler(data, cfg.crop, rng)
    ckpt = out / "checkpoint.pt"
    step = 0
    running = []  # the losses since the last log row
    log_path = out / "train_log.csv"
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        torch.set_rng_state(state["torch_rng"])
        rng.bit_generator.state = state["np_rng"]
        step = state["step"]
        running = list(state.get("running", []))
        truncate_log(log_path, step)
    elif log_path.exists():
        log_path.unlink()
    bar = tqdm(total=cfg.steps, initial=step, desc=desc, disable=not progress, unit="step")
    t_start = time.perf_counter()
    model.train()
    with open(log_path, "a", newline="") as f:
        writer = csv.writer(f)
        if step == 0:
            writer.writerow(["step", "loss", "lr", "elapsed_s"])
        while step < cfg.steps:
            x, y, w = sampler.sample(cfg.batch_size)
            loss = masked_bce(model(x.contiguous(memory_format=torch.channels_last)), y, w,
                              cfg.pos_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            running.append(loss.item())
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                writer.writerow([step, float(np.mean(running)), sched.get_last_lr()[0],
                                 round(time.perf_counter() - t_start, 2)])
                f.flush()
                bar.set_postfix(loss=f"{np.mean(running):.4f}")
                running = []
            if step % cfg.checkpoint_every == 0 and step < cfg.steps:
                tmp = ckpt.with_suffix(".tmp")
                torch.save({"model": model.state_dict(), "opt": opt.state_dict(),
                            "sched": sched.state_dict(), "torch_rng": torch.get_rng_state(),
                            "np_rng": rng.bit_generator.state, "step": step,
                            "running": running}, tmp)
                os.replace(tmp, ckpt)
    bar.close()
    tmp = weights.with_suffix(".tmp")
    torch.save(model.state_dict(), tmp)
    os.replace(tmp, weights)
    meta = {"model": model_cfg.to_dict(), "train": asdict(cfg), "n_parameters": n_parameters(model),
            "maps": [d.map_id for d in data], "n_snapshots": int(sum(len(d.inputs) for d in data)),
            "train_time_s_last_session": round(time.perf_counter() - t_start, 1), **(extra or {})}
    (out / "member.json").write_text(json.dumps(meta, indent=1))
    if ckpt.exists():
        ckpt.unlink()
    return weights
