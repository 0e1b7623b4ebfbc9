"""MapExRL's learned policies (paper section IV; SPEC section 8) on Stable-Baselines3.

* :class:`MapEncoderExtractor`: the map encoder as an SB3 features extractor: three
  convolutions and one fully connected layer give C = 256 map features, concatenated with the
  observation's vector parts (frontier vector and budget). SAC keeps separate extractors for the
  actor and the critic (``share_features_extractor=False``), as the paper does.
* :func:`train_sac`: SAC on the frontier environment (MapExRL, or No-Pred with
  ``variant="no_pred"``) with the paper's hyper-parameters; :func:`train_ppo`: PPO on the
  motion-primitive environment. Both log to TensorBoard and CSV, show a progress bar, write
  checkpoints (SAC's include the replay buffer) and resume from the last one when rerun.
* :class:`SACFrontierPlanner` / :class:`MotionPrimitivePolicy`: trained policies behind the
  planner interface, so the evaluation runner treats them like every other method.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from .config import POLICY_FILE, REPO_ROOT, Config
from .planners import Planner

WEIGHTS_ROOT = REPO_ROOT / "weights" / "policies"


class MapEncoderExtractor(BaseFeaturesExtractor):
    """Map encoder (3 conv + 1 FC -> ``map_features``) concatenated with the vector observations.

    Args:
        observation_space: a Dict with an image key ``"map"`` (1 x 128 x 128, uint8) and any number
            of 1-D Box keys, concatenated in sorted key order.
        channels: output channels of the three convolutions (kernels 8/4/3, strides 4/2/2).
        map_features: size of the map embedding (the paper's C = 256).
    """

    def __init__(self, observation_space: spaces.Dict, channels: tuple[int, int, int] = (16, 32, 32),
                 map_features: int = 256):
        vec_keys = sorted(k for k in observation_space.spaces if k != "map")
        n_vec = sum(int(np.prod(observation_space[k].shape)) for k in vec_keys)
        super().__init__(observation_space, features_dim=map_features + n_vec)
        c_in = observation_space["map"].shape[0]
        c1, c2, c3 = channels
        self.cnn = nn.Sequential(
            nn.Conv2d(c_in, c1, 8, stride=4), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=2), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros((1,) + observation_space["map"].shape)).shape[1]
        self.fc = nn.Sequential(nn.Linear(n_flat, map_features), nn.ReLU())
        self.vec_keys = vec_keys

    def forward(self, obs: dict) -> torch.Tensor:
        parts = [self.fc(self.cnn(obs["map"]))] + [obs[k].flatten(1) for k in self.vec_keys]
        return torch.cat(parts, dim=1)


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
    """Predictor of the environment (name in :data:`mapexrl.predictors.PREDICTORS`)."""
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


class _Progress(BaseCallback):
    """tqdm progress bar over the run's total steps (SB3's own needs ``rich``)."""

    def __init__(self, total: int, desc: str, enabled: bool = True):
        super().__init__()
        self.total, self.desc, self.enabled = total, desc, enabled

    def _on_training_start(self):
        from tqdm.auto import tqdm
        self.bar = tqdm(total=self.total, initial=self.model.num_timesteps, desc=self.desc,
                        disable=not self.enabled, unit="step")

    def _on_step(self) -> bool:
        self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self):
        self.bar.close()


class _Checkpoint(BaseCallback):
    """Atomic checkpoints: model (+ replay buffer for off-policy algorithms) + step count + the
    training wall and CPU time up to the checkpoint, summed over invocations (``clock``)."""

    def __init__(self, folder: Path, every: int, replay: bool, clock: "_Clock"):
        super().__init__()
        self.folder, self.every, self.replay, self.clock = folder, every, replay, clock

    def _on_step(self) -> bool:
        if self.model.num_timesteps % self.every == 0:
            save_checkpoint(self.model, self.folder, self.replay,
                            {**self.clock.totals(), "invocations": self.clock.invocations})
        return True


class _Clock:
    """Wall and CPU time of a run across invocations: what the checkpoint it resumed from had
    recorded plus this invocation's (the time lost after the last checkpoint of a killed
    invocation is not counted: it was redone)."""

    def __init__(self, before: dict):
        self.wall0, self.cpu0 = float(before.get("wall_s", 0.0)), float(before.get("cpu_s", 0.0))
        self.invocations = int(before.get("invocations", 0)) + 1
        self.t, self.cpu = time.perf_counter(), time.process_time()

    def totals(self) -> dict:
        return {"wall_s": round(self.wall0 + time.perf_counter() - self.t, 1),
                "cpu_s": round(self.cpu0 + time.process_time() - self.cpu, 1)}


def save_checkpoint(model, folder: Path, replay: bool, times: dict | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "model.tmp.zip"
    model.save(tmp)
    if replay:
        tmp_rb = folder / "replay_buffer.tmp.pkl"
        model.save_replay_buffer(tmp_rb)
        os.replace(tmp_rb, folder / "replay_buffer.pkl")
    os.replace(tmp, folder / "model.zip")
    tmp_step = folder / "step.tmp.json"
    tmp_step.write_text(json.dumps({"num_timesteps": int(model.num_timesteps), **(times or {})}))
    os.replace(tmp_step, folder / "step.json")


def _run_info(cfg, variant: str) -> dict:
    from .evaluation import code_version
    return {"variant": variant, "config": asdict(cfg), "code_version": code_version(),
            "torch": torch.__version__}


def _train(algo_name: str, make_env, cfg, out_dir: Path, variant: str, progress: bool):
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor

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
    info = _run_info(cfg, variant)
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
    clock = _Clock(before)
    if remaining > 0:
        model.learn(total_timesteps=remaining, reset_num_timesteps=False,
                    callback=[_Progress(cfg.total_steps, f"{variant}", progress),
                              _Checkpoint(ckpt, cfg.checkpoint_every, replay, clock)])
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


def training_log(run_dir: str | Path) -> "pd.DataFrame":
    """Every scalar SB3 logged for a run, from its TensorBoard event files: columns ``step``
    (environment steps), ``tag`` (e.g. ``rollout/ep_rew_mean``), ``value``, ``wall_time`` and
    ``invocation`` (0, 1, ... for a run resumed after interruptions). Where an interrupted
    invocation logged past the checkpoint the next one resumed from, the later values are kept."""
    import pandas as pd
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(Path(run_dir, "logs").glob("events.out.tfevents.*"),
                   key=lambda f: float(f.name.split(".")[3]))  # by creation time
    frames = []
    for k, f in enumerate(files):
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        rows = [(e.step, tag, e.value, e.wall_time) for tag in acc.Tags()["scalars"]
                for e in acc.Scalars(tag)]
        frames.append(pd.DataFrame(rows, columns=["step", "tag", "value", "wall_time"]).assign(invocation=k))
    if not frames:
        return pd.DataFrame(columns=["step", "tag", "value", "wall_time", "invocation"])
    for k in range(len(frames) - 1):  # drop what a later invocation redid
        later = [fr.step.min() for fr in frames[k + 1:] if len(fr)]
        if later:
            frames[k] = frames[k][frames[k].step < min(later)]
    return pd.concat(frames, ignore_index=True).sort_values(["tag", "step"], ignore_index=True)


def export_policy(model, path: str | Path) -> Path:
    """Write the policy of a trained SB3 model (or of its ``model.zip``) without the optimizer
    state and the training data: what evaluation needs, a third of the full model's size. It is
    the plain SB3 policy format (``SACPolicy.load`` / ``ActorCriticPolicy.load``)."""
    if isinstance(model, (str, Path)):
        from stable_baselines3 import PPO, SAC
        from stable_baselines3.common.save_util import load_from_zip_file
        data, _, _ = load_from_zip_file(model, device="cpu", load_data=True)
        algo = SAC if "tau" in data else PPO  # an off-policy algorithm
        model = algo.load(model, device="cpu")
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    model.policy.save(str(tmp))
    os.replace(tmp, path)
    return path


def load_policy(path: str | Path, kind: str):
    """A policy written by :func:`export_policy` (``kind`` "sac" or "ppo"), on the CPU; a clear
    error names the file when it is missing or is not such a policy."""
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy
    from stable_baselines3.sac.policies import MultiInputPolicy
    path = Path(path)
    notebook = {"sac": "notebooks/02_train_mapexrl.ipynb",
                "ppo": "notebooks/03_train_motion_primitive.ipynb"}[kind]
    if not path.exists():
        variant = {"sac": "mapexrl|no_pred", "ppo": "motion_primitive"}[kind]
        raise FileNotFoundError(f"{path}: no trained policy; train it with {notebook} "
                                f"(python -m mapexrl train {variant})")
    cls = MultiInputPolicy if kind == "sac" else MultiInputActorCriticPolicy
    try:
        policy = cls.load(str(path), device="cpu")
    except Exception as err:  # a truncated download, a full model.zip, another algorithm
        raise ValueError(f"{path}: not a trained {kind.upper()} policy ({type(err).__name__}: "
                         f"{err}). A full SB3 model.zip becomes one with "
                         f"mapexrl.policies.export_policy(zip, path); otherwise retrain it with "
                         f"{notebook}") from None
    policy.set_training_mode(False)
    return policy


def train_sac(out_dir: str | Path | None = None, variant: str = "mapexrl", cfg: SACConfig = SACConfig(),
              progress: bool = True, data_dir=None) -> Path:
    """Train MapExRL (``variant="mapexrl"``) or No-Pred (``"no_pred"``); resumable."""
    from .envs import FrontierExplorationEnv
    from .predictors import make_predictor

    if variant not in ("mapexrl", "no_pred"):
        raise ValueError(f"variant must be 'mapexrl' or 'no_pred', got {variant!r}")
    out_dir = Path(out_dir or WEIGHTS_ROOT / variant)
    return _train("sac", lambda: FrontierExplorationEnv(
        maps=training_maps(cfg, data_dir), predictor=lambda m: make_predictor(cfg.predictor, m),
        use_prediction=variant == "mapexrl", data_dir=data_dir), cfg, out_dir, variant, progress)


def training_maps(cfg: SACConfig, data_dir=None):
    """The maps SAC trains on: ``cfg.maps`` (a split name), plus ``cfg.generated_maps``
    generated plans."""
    if not cfg.generated_maps:
        return cfg.maps
    from .envs.common import resolve_maps
    from .prediction.ensemble import _generated_map
    from .prediction.sets import PREDICTOR_GENERATED_SEEDS
    seeds = list(PREDICTOR_GENERATED_SEEDS)
    if cfg.generated_maps > len(seeds):
        raise ValueError(f"generated_maps={cfg.generated_maps}: at most {len(seeds)} (the "
                         f"predictor's training plans)")
    return resolve_maps(cfg.maps, data_dir) + [_generated_map(s) for s in seeds[:cfg.generated_maps]]


def train_ppo(out_dir: str | Path | None = None, cfg: PPOConfig = PPOConfig(), progress: bool = True,
              data_dir=None) -> Path:
    """Train the RL Motion Primitive baseline (PPO); resumable."""
    from .envs import MotionPrimitiveEnv
    from .predictors import make_predictor

    out_dir = Path(out_dir or WEIGHTS_ROOT / "motion_primitive")
    return _train("ppo", lambda: MotionPrimitiveEnv(
        maps=cfg.maps, predictor=lambda m: make_predictor(cfg.predictor, m), data_dir=data_dir),
        cfg, out_dir, "motion_primitive", progress)


# --- trained policies as planners -------------------------------------------------------------
class SACFrontierPlanner(Planner):
    """A trained SAC policy choosing among the top-N frontier slots (deterministic actions)."""

    name = "mapexrl"
    uses_prediction = True
    use_prediction = True
    default_path = WEIGHTS_ROOT / "mapexrl" / POLICY_FILE

    def __init__(self, path: str | Path | None = None, cfg: Config = Config()):
        self.model = load_policy(path or self.default_path, "sac")
        self.cfg = cfg

    def choose(self, decision) -> int:
        from .observation import decision_slots, frontier_vector, robot_image
        grid = decision.mean if self.use_prediction else decision.observed
        slots = decision_slots(decision, self.cfg, self.use_prediction)
        obs = {"map": robot_image(grid, decision.pose),
               "frontiers": frontier_vector(decision, self.cfg, self.use_prediction)}
        action, _ = self.model.predict(obs, deterministic=True)
        slot = int(np.argmax(np.where(slots.valid, np.asarray(action).reshape(-1), -np.inf)))
        return int(slots.index[slot])


class NoPredPlanner(SACFrontierPlanner):
    name = "no_pred"
    uses_prediction = False
    use_prediction = False
    default_path = WEIGHTS_ROOT / "no_pred" / POLICY_FILE


class MotionPrimitivePolicy(Planner):
    """The PPO motion-primitive policy; runs its own step loop (no frontier decisions)."""

    name = "motion_primitive"
    default_path = WEIGHTS_ROOT / "motion_primitive" / POLICY_FILE

    def __init__(self, path: str | Path | None = None, deterministic: bool = False):
        #: sample the moves (seeded per episode) rather than take the most likely one: the
        #: argmax policy walks into a wall and stays there (docs/deviations.md)
        self.deterministic = deterministic
        self.model = load_policy(path or self.default_path, "ppo")

    def choose(self, decision) -> int:  # pragma: no cover - never called (own loop)
        raise NotImplementedError

    def run_episode(self, sim, start, seed=None) -> dict:
        from .envs.motion import CHECK_EVERY, MOVES
        from .observation import robot_image
        sim.reset(start)
        budget = sim.cfg.episode.budget_steps
        torch.manual_seed(0 if seed is None else int(seed))
        while not sim.done:
            obs = {"map": robot_image(sim.observed, sim.pose),
                   "budget": np.float32([sim.remaining_budget / budget])}
            action, _ = self.model.predict(obs, deterministic=self.deterministic)
            dr, dc = MOVES[int(action)]
            sim.move(int(dr), int(dc))
            if sim.remaining_budget <= 0 or sim.steps % CHECK_EVERY == 0:
                sim.check_termination()
        return sim.summary()
