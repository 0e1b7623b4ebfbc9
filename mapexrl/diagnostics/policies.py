"""What the trained frontier policies see and pick: observation statistics, training scalars,
and which of the N slots a policy chooses."""
from __future__ import annotations

import collections

import numpy as np
import pandas as pd

from ..envs import FrontierExplorationEnv
from ..observation import decision_slots
from ..registry import make_predictor
from ..rl.logs import training_log
from ..simulator import Simulator
from ..starts import load_eval_starts

#: training scalars reported, at these decision steps
TAGS = ("rollout/ep_rew_mean", "train/ent_coef", "train/critic_loss", "train/actor_loss")
STEPS = (1500, 2500, 5000, 7500, 10000)


def observation_stats(policy, maps="train", predictor: str = "ensemble", decisions: int = 300,
                      seed: int = 123) -> dict:
    """The frontier environment's observation (min, max and std of each frontier-vector entry,
    the mean map-image value) and reward per decision while ``policy`` (an SB3 policy) acts
    deterministically for ``decisions`` decisions."""
    env = FrontierExplorationEnv(maps=maps, predictor=predictor)
    obs, _ = env.reset(seed=seed)
    feats, rews, img = [], [], []
    for t in range(decisions):
        a, _ = policy.predict(obs, deterministic=True)
        feats.append(obs["frontiers"].copy())
        img.append(obs["map"].mean())
        obs, r, term, trunc, _ = env.step(a)
        rews.append(r)
        if term or trunc:
            obs, _ = env.reset(seed=1000 + t)
    F = np.array(feats)
    return {"decisions": len(F),
            "reward_per_decision": {"mean": float(np.mean(rews)), "std": float(np.std(rews)),
                                    "min": float(np.min(rews)), "max": float(np.max(rews)),
                                    "p95": float(np.percentile(rews, 95))},
            "frontier_vector": {"min": F.min(0).round(3).tolist(), "max": F.max(0).round(3).tolist(),
                                "std": F.std(0).round(3).tolist()},
            "map_image_mean_uint8": float(np.mean(img))}


def training_scalars(run_dir, tags=TAGS, steps=STEPS) -> dict:
    """For each tag, its last logged value at or before each of ``steps``."""
    log = training_log(run_dir)
    out = {}
    for tag in tags:
        g = log[log.tag == tag].set_index("step").value
        out[tag] = {str(int(s)): round(float(g[g.index <= s].iloc[-1]), 3) for s in steps
                    if (g.index <= s).any()}
    return out


def slot_choices(planner, maps_, predictor: str = "ensemble", n_starts: int = 3) -> pd.DataFrame:
    """Per map: the mean reward, decisions, how often ``planner`` (a trained frontier agent)
    picks MapEx's frontier, and the histogram of its slots (slot 0 = its set's best; -1 = a
    frontier outside the slots)."""
    starts = load_eval_starts(maps_, n_starts)
    rows = []
    for m in maps_:
        sim = Simulator(m, make_predictor(predictor, m))
        hist, agree, n, rewards = collections.Counter(), 0, 0, []
        for i, start in enumerate(starts[m.map_id]):
            planner.reset(i)
            sim.reset(start)
            while (d := sim.decide()) is not None:
                k = planner.choose(d)
                slots = decision_slots(d, None, planner.use_prediction)
                hist[int(np.flatnonzero(slots.index == k)[0]) if k in slots.index else -1] += 1
                agree += int(k == int(np.argmax(np.where(d.candidate, d.mapex_score, -np.inf))))
                n += 1
                sim.drive(d, k)
            rewards.append(sim.reward)
        rows.append({"map": m.paper_name or m.map_id, "reward": float(np.mean(rewards)),
                     "decisions": n, "MapEx's pick": agree / max(n, 1),
                     **{f"slot {s}": c for s, c in sorted(hist.items())}})
    return pd.DataFrame(rows).fillna(0)
