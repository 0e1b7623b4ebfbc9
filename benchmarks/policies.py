"""SAC throughput on this machine: gradient steps per second of the paper's update (batch 256,
separate actor/critic encoders, 2 threads) and decisions per second of the frontier environment
with the ensemble predictor (observed-only when no weights exist); from these, the projected wall
time of the paper-profile run (10 000 decisions x 4 gradient steps)."""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from mapexrl.artifacts import PREDICTOR_WEIGHTS
from mapexrl.envs import FrontierExplorationEnv
from mapexrl.registry import predictor_factory
from mapexrl.rl import extractor, training

from .core import fig


def run(quick: bool = False) -> dict:
    from stable_baselines3 import SAC

    torch.set_num_threads(2)
    name = "ensemble" if (PREDICTOR_WEIGHTS / "manifest.json").exists() else "observed"
    env = FrontierExplorationEnv(maps="train", predictor=predictor_factory(name))
    cfg = training.SACConfig()
    model = SAC("MultiInputPolicy", env, batch_size=cfg.batch_size, buffer_size=2000,
                learning_starts=0, gradient_steps=cfg.gradient_steps, tau=cfg.tau,
                learning_rate=cfg.learning_rate, seed=0, device="cpu",
                policy_kwargs=dict(features_extractor_class=extractor.MapEncoderExtractor,
                                   share_features_extractor=False, net_arch=list(cfg.net_arch)))
    from stable_baselines3.common.logger import configure
    model.set_logger(configure(None, []))
    n_dec = 30 if quick else 120
    # 1. decisions/s: random actions through the environment
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    for i in range(n_dec):
        obs, _, term, _, _ = env.step(env.action_space.sample())
        model.replay_buffer.add({k: v[None] for k, v in obs.items()}, {k: v[None] for k, v in obs.items()},
                                env.action_space.sample()[None], np.zeros(1), np.array([term]), [{}])
        if term:
            obs, _ = env.reset(seed=i)
    dps = n_dec / (time.perf_counter() - t)
    # 2. gradient steps/s of the SAC update at batch 256 (sampled from the transitions above)
    model.train(gradient_steps=2, batch_size=cfg.batch_size)  # warm-up
    n_grad = 8 if quick else 40
    t = time.perf_counter()
    model.train(gradient_steps=n_grad, batch_size=cfg.batch_size)
    gps = n_grad / (time.perf_counter() - t)
    n_params = sum(p.numel() for p in model.policy.parameters())
    projected_h = (cfg.total_steps / dps + cfg.total_steps * cfg.gradient_steps / gps) / 3600
    same = first_actions_identical(40 if quick else 200)
    return {"sac_first_actions_identical": fig(same, f"1 = two runs, same seed, same first "
                                                     f"{40 if quick else 200} actions (paper network)",
                                               "1"),
            "sac_decisions_per_s": fig(dps, f"decisions/s ({name} predictor)"),
            "sac_gradient_steps_per_s": fig(gps, "gradient steps/s (batch 256, 2 threads)"),
            "sac_policy_parameters": fig(n_params, "parameters (actor + critics + targets)"),
            "sac_paper_run_projected_h": fig(projected_h, "h (10k decisions x 4 gradient steps)",
                                             "<= 3 h")}


def first_actions_identical(n: int = 200, learning_starts: int = 100) -> float:
    """Two fresh SAC runs with the paper's network and update (batch 256, 4 gradient steps) and
    the same seed, observed-only predictor on the training maps: 1.0 when their first ``n``
    actions (``n - learning_starts`` of them after updates began) are bit-identical."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    cfg = training.SACConfig()
    runs = []
    for _ in range(2):
        env = FrontierExplorationEnv(maps="train", predictor="observed")
        model = SAC("MultiInputPolicy", env, batch_size=cfg.batch_size, buffer_size=1000,
                    learning_starts=min(learning_starts, n // 2), gradient_steps=cfg.gradient_steps,
                    tau=cfg.tau, learning_rate=cfg.learning_rate, seed=0, device="cpu",
                    policy_kwargs=dict(features_extractor_class=extractor.MapEncoderExtractor,
                                       share_features_extractor=False, net_arch=list(cfg.net_arch)))
        seen = []

        class Record(BaseCallback):
            def _on_step(self):
                seen.append(np.array(self.locals["actions"]).copy())
                return True

        model.learn(total_timesteps=n, callback=Record())
        runs.append(np.concatenate(seen))
    return float(len(runs[0]) == n and np.array_equal(runs[0], runs[1]))
