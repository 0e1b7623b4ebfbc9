# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 03 · Train the RL Motion Primitive baseline (PPO)
#
# PPO from Stable-Baselines3 on the motion-primitive environment (8 compass moves of 0.6 m; reward for newly observed cells, penalty on collisions), the same number of environment steps as SAC's decision steps. Checkpoints every 1000 steps; rerunning resumes.

# %% tags=["parameters"]
# Parameters (papermill; the names of `python -m mapexrl train motion_primitive`)
profile = "paper"  # quick or paper
seed = 0  # seed of PPO and of the environment
budget = None  # B: steps per episode (None: the paper's 500)
out = None  # run folder (None: the run's, mapexrl.pipeline.stage_paths: weights/policies/motion_primitive on the KTH maps, under work/quick for quick)
data = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the run's: figures/ on the KTH maps)
from_scratch = False  # delete the run folder first

# %%
import shutil
import time
from dataclasses import replace
from pathlib import Path

from IPython.display import Image, display

from mapexrl import viz
from mapexrl.config import configure
from mapexrl.pipeline import stage_paths
from mapexrl.rl import logs, training

paths = stage_paths(profile, data)  # where this run writes (other maps than KTH: under work/generated/)
out = Path(out or paths.policies / "motion_primitive")
fig_dir = Path(fig_dir or paths.figures)
if from_scratch and out.exists():
    shutil.rmtree(out)
cfg = training.PROFILES["ppo"][profile]
cfg = replace(cfg, seed=seed, predictor=paths.own_predictor(cfg.predictor))  # the run's ensemble
t = time.perf_counter()
training.train_ppo(out, cfg=cfg, data_dir=data, env_cfg=configure(budget=budget, data=data))
print(f"this run: {time.perf_counter() - t:.1f} s; weights in {out}")

# %%
# every scalar SB3 logged, from the TensorBoard files of all invocations (a resumed run included)
log = logs.training_log(out)
path = viz.draw_training_log(log, fig_dir / f"training_motion_primitive{paths.suffix}.png",
                             "PPO training, motion primitives", "shaping reward (new cells - collisions)",
                             decisions=False)
display(Image(filename=str(path)))
rew = log[log.tag == "rollout/ep_rew_mean"]
print(f"{len(rew)} logged points up to step {rew.step.max()}; last mean episode reward {rew.value.iloc[-1]:.1f}"
      if len(rew) else "no training episode finished within the logged steps (a very short run): no reward curve")
