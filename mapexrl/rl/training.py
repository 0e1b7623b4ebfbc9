"""Training of the learned policies: SAC on the frontier environment (MapExRL, or No-Pred with
``variant="no_pred"``) with the paper's hyper-parameters, PPO on the motion-primitive
environment. Both log to TensorBoard and CSV, show a progress bar, write checkpoints (SAC's
include the replay buffer) and resume from the last one when rerun.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from ..progress import tqdm

from ..artifacts import POLICY_FILE, POLICY_ROOT, code_version
from ..config import Config
from ..envs import FrontierExplorationEnv, MotionPrimitiveEnv
from ..envs.common import resolve_maps
from ..prediction.sets import PREDICTOR_GENERATED_SEEDS
from ..registry import predictor_factory
from ..sources import generated_map
from .checkpoints import CheckpointCallback, Clock, export_policy
from .extractor import MapEncoderExtractor


@dataclass(frozen=True)
class SACConfig:
    """SPEC section 8 (the paper's values) plus what the paper leaves open."""

    total_steps: int = 10_000
    """Decision steps (environment steps of the frontier environment)."""
    gamma: float = 0.99
    batch_size: int = 256
    buffer_size: int = 10_000
    learning_starts: int = 1_000
    train_freq: int = 1
    gradient_steps: int = 4
    tau: float = 0.02
    learning_rate: float = 7.3e-4
    net_arch: tuple[int, ...] = (256, 256)
    cnn_channels: tuple[int, int, int] = (16, 32, 32)
    map_features: int = 256
    checkpoint_every: int = 500
    seed: int = 0
    threads: int = 2
    predictor: str = "ensemble"
    """Predictor of the environment (a name of :mod:`mapexrl.registry`)."""
    maps: str = "train"
    # --- not in the paper: knobs for the experiments of results/diagnostics/README.md ---
    reward_scale: float = 1.0
    """SAC learns from reward x reward_scale (the paper: 1); the episode log keeps the paper's."""
    generated_maps: int = 0
    """Generated floor plans added to the training maps: the predictor's training plans
    (:data:`mapexrl.prediction.sets.PREDICTOR_GENERATED_SEEDS`), never a test map."""


@dataclass(frozen=True)
class PPOConfig:
    total_steps: int = 10_000
    """Environment steps (the same number as SAC's decision steps, SPEC section 9)."""
    n_steps: int = 500
    batch_size: int = 100
    n_epochs: int = 4
    gamma: float = 0.99
    learning_rate: float = 3e-4
    ent_coef: float = 0.01
    net_arch: tuple[int, ...] = (256, 256)
    cnn_channels: tuple[int, int, int] = (16, 32, 32)
    map_features: int = 256
    checkpoint_every: int = 1_000
    seed: int = 0
    threads: int = 2
    predictor: str = "ensemble"
    maps: str = "train"


PROFILES = {
    "sac": {"quick": SACConfig(total_steps=120, learning_starts=40, batch_size=32, buffer_size=200,
                               gradient_steps=1, checkpoint_every=40, predictor="observed"),
            "paper": SACConfig()},
    "ppo": {"quick": PPOConfig(total_steps=200, n_steps=50, batch_size=25, n_epochs=1,
                               checkpoint_every=100, predictor="observed"),
            "paper": PPOConfig()},
}


class ProgressCallback(BaseCallback):
    """tqdm progress bar over the run's total steps (SB3's own needs ``rich``)."""

    def __init__(self, total: int, desc: str, enabled: bool = True):
        super().__init__()
        self.total, self.desc, self.enabled = total, desc, enabled

    def _on_training_start(self):
        self.bar = tqdm(total=self.total, initial=self.model.num_timesteps, desc=self.desc,
                        disable=not self.enabled, unit="step")

    def _on_step(self) -> bool:
        self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self):
        self.bar.close()


def _run_info(cfg, variant: str, env_cfg: Config | None) -> dict:
    env = {"env_config": env_cfg.to_dict()} if env_cfg is not None else {}
    return {"variant": variant, "config": asdict(cfg), **env, "code_version": code_version(),
            "torch": torch.__version__}


def train(algo_name: str, make_env, cfg, out_dir: Path, variant: str, progress: bool = True,
          env_cfg: Config | None = None) -> Path:
    """Train ``algo_name`` ("sac" or "ppo") on ``make_env()`` into ``out_dir`` with the
    configuration ``cfg`` (``env_cfg``: the environment's, recorded in ``run.json``); resumes
    from the last checkpoint, returns the exported policy file (``out_dir/policy.pt``; a
    finished run returns it at once)."""

    out_dir = Path(out_dir)
    final = out_dir / POLICY_FILE
    if final.exists():
        return final
    if (out_dir / "model.zip").exists():  # trained, policy not exported yet (interrupted)
        return export_policy(out_dir / "model.zip", final)
    torch.set_num_threads(cfg.threads)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = out_dir / "checkpoint"
    resuming = (ckpt / "model.zip").exists()
    info = _run_info(cfg, variant, env_cfg)
    if resuming and (out_dir / "run.json").exists():
        # resuming: keep what the earlier invocations recorded, note this one's code version
        info = {**json.loads((out_dir / "run.json").read_text()),
                "code_version_resumed": info["code_version"]}
    (out_dir / "run.json").write_text(json.dumps(info, indent=1))
    # a resumed run appends to the episode log, and keeps the CSV log of the earlier invocation
    # (SB3 truncates progress.csv); TensorBoard writes one event file per invocation anyway
    env = Monitor(make_env(), str(out_dir / "monitor"), allow_early_resets=True,
                  override_existing=not resuming)
    scale = float(getattr(cfg, "reward_scale", 1.0))
    if scale != 1.0:  # outside the Monitor, which logs the paper's reward
        env = gym.wrappers.TransformReward(env, lambda r: r * scale)
    old_csv = out_dir / "logs" / "progress.csv"
    if resuming and old_csv.exists() and old_csv.stat().st_size:
        os.replace(old_csv, out_dir / "logs" / f"progress.{time.strftime('%Y%m%dT%H%M%S')}.csv")
    algo = SAC if algo_name == "sac" else PPO
    policy_kwargs = dict(features_extractor_class=MapEncoderExtractor,
                         features_extractor_kwargs=dict(channels=tuple(cfg.cnn_channels),
                                                        map_features=cfg.map_features),
                         net_arch=list(cfg.net_arch))
    replay = algo_name == "sac"
    if resuming:
        model = algo.load(ckpt / "model.zip", env=env, device="cpu")
        if replay and (ckpt / "replay_buffer.pkl").exists():
            model.load_replay_buffer(ckpt / "replay_buffer.pkl")
    elif algo_name == "sac":
        policy_kwargs["share_features_extractor"] = False
        model = SAC("MultiInputPolicy", env, gamma=cfg.gamma, batch_size=cfg.batch_size,
                    buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
                    train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps, tau=cfg.tau,
                    learning_rate=cfg.learning_rate, policy_kwargs=policy_kwargs, seed=cfg.seed,
                    device="cpu", verbose=0)
    else:
        model = PPO("MultiInputPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                    n_epochs=cfg.n_epochs, gamma=cfg.gamma, learning_rate=cfg.learning_rate,
                    ent_coef=cfg.ent_coef, policy_kwargs=policy_kwargs, seed=cfg.seed,
                    device="cpu", verbose=0)
    model.set_logger(configure(str(out_dir / "logs"), ["csv", "tensorboard"]))
    remaining = cfg.total_steps - model.num_timesteps
    t, cpu = time.perf_counter(), time.process_time()
    try:
        before = json.loads((ckpt / "step.json").read_text()) if resuming else {}
    except (OSError, ValueError):  # no step.json, or one from before it carried the times
        before = {}
    clock = Clock(before)
    if remaining > 0:
        model.learn(total_timesteps=remaining, reset_num_timesteps=False,
                    callback=[ProgressCallback(cfg.total_steps, f"{variant}", progress),
                              CheckpointCallback(ckpt, cfg.checkpoint_every, replay, clock)])
    info = json.loads((out_dir / "run.json").read_text())
    info["train_time_s_last_session"] = round(time.perf_counter() - t, 1)
    info["cpu_time_s_last_session"] = round(time.process_time() - cpu, 1)  # all threads
    totals = clock.totals()  # every invocation (the redone part of a killed one excluded)
    info["train_time_s"], info["cpu_time_s"] = totals["wall_s"], totals["cpu_s"]
    info["invocations"] = int(before.get("invocations", 0)) + 1
    info["num_timesteps"] = int(model.num_timesteps)
    (out_dir / "run.json").write_text(json.dumps(info, indent=1))
    # the full model after run.json: a model.zip present means the run is recorded complete
    tmp = out_dir / "model.tmp.zip"
    model.save(tmp, exclude=["replay_buffer"])
    os.replace(tmp, out_dir / "model.zip")
    return export_policy(model, final)


def train_sac(out_dir: str | Path | None = None, variant: str = "mapexrl", cfg: SACConfig = SACConfig(),
              progress: bool = True, data_dir=None, env_cfg: Config = Config()) -> Path:
    """Train MapExRL (``variant="mapexrl"``) or No-Pred (``"no_pred"``) on episodes of
    ``env_cfg`` (budget, N, ...); resumable."""
    if variant not in ("mapexrl", "no_pred"):
        raise ValueError(f"variant must be 'mapexrl' or 'no_pred', got {variant!r}")
    out_dir = Path(out_dir or POLICY_ROOT / variant)
    return train("sac", lambda: FrontierExplorationEnv(
        maps=training_maps(cfg, data_dir), predictor=predictor_factory(cfg.predictor),
        use_prediction=variant == "mapexrl", cfg=env_cfg, data_dir=data_dir), cfg, out_dir, variant,
        progress, env_cfg)


def training_maps(cfg: SACConfig, data_dir=None):
    """The maps SAC trains on: ``cfg.maps`` (a split name), plus ``cfg.generated_maps``
    generated plans."""
    if not cfg.generated_maps:
        return cfg.maps
    seeds = list(PREDICTOR_GENERATED_SEEDS)
    if cfg.generated_maps > len(seeds):
        raise ValueError(f"generated_maps={cfg.generated_maps}: at most {len(seeds)} (the "
                         f"predictor's training plans)")
    return resolve_maps(cfg.maps, data_dir) + [generated_map(s) for s in seeds[:cfg.generated_maps]]


def train_ppo(out_dir: str | Path | None = None, cfg: PPOConfig = PPOConfig(), progress: bool = True,
              data_dir=None, env_cfg: Config = Config()) -> Path:
    """Train the RL Motion Primitive baseline (PPO) on episodes of ``env_cfg``; resumable."""
    out_dir = Path(out_dir or POLICY_ROOT / "motion_primitive")
    return train("ppo", lambda: MotionPrimitiveEnv(
        maps=cfg.maps, predictor=predictor_factory(cfg.predictor), cfg=env_cfg, data_dir=data_dir),
        cfg, out_dir, "motion_primitive", progress, env_cfg)
