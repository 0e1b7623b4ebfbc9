"""Observation statistics of the frontier environment (training maps, the trained MapExRL policy
acting, 300 decisions) and the SAC training scalars of its run, into
results/diagnostics/observation_and_training_stats.json:

    python tools/policy_stats.py

A diagnostic (results/diagnostics/README.md), not a table of the paper."""
import json
import numpy as np
import pandas as pd
from mapexrl.artifacts import POLICY_ROOT, policy_path
from mapexrl.envs import FrontierExplorationEnv
from mapexrl.registry import predictor_factory
from mapexrl.rl.checkpoints import load_policy
from mapexrl.rl.logs import training_log

pol = load_policy(policy_path("mapexrl"), "sac")
env = FrontierExplorationEnv(maps="train", predictor=predictor_factory("ensemble"))
obs, _ = env.reset(seed=123)
F, rews, img = [], [], []
for t in range(300):
    a, _ = pol.predict(obs, deterministic=True)
    F.append(obs["frontiers"].copy()); img.append(obs["map"].mean())
    obs, r, term, trunc, _ = env.step(a)
    rews.append(r)
    if term or trunc:
        obs, _ = env.reset(seed=1000 + t)
F = np.array(F)
out = {"decisions": len(F), "reward_per_decision": {"mean": float(np.mean(rews)), "std": float(np.std(rews)),
       "min": float(np.min(rews)), "max": float(np.max(rews)), "p95": float(np.percentile(rews, 95))},
       "frontier_vector": {"min": F.min(0).round(3).tolist(), "max": F.max(0).round(3).tolist(),
                           "std": F.std(0).round(3).tolist()},
       "map_image_mean_uint8": float(np.mean(img))}
log = training_log(POLICY_ROOT / "mapexrl")
for tag in ("rollout/ep_rew_mean", "train/ent_coef", "train/critic_loss", "train/actor_loss"):
    g = log[log.tag == tag].set_index("step").value
    out[tag] = {str(int(s)): round(float(g[g.index <= s].iloc[-1]), 3) for s in (1500, 2500, 5000, 7500, 10000) if (g.index <= s).any()}
print(json.dumps(out, indent=1))
from mapexrl.config import REPO_ROOT
(REPO_ROOT / "results" / "diagnostics" / "observation_and_training_stats.json").write_text(json.dumps(out, indent=1))
