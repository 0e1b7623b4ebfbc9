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
out = None  # run folder (None: weights/policies/motion_primitive, or under work/quick for quick)
data = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
from_scratch = False  # delete the run folder first

# %%
import shutil
import time
from dataclasses import replace
from pathlib import Path

from IPython.display import Image, display

from mapexrl import viz
from mapexrl.artifacts import POLICY_ROOT
from mapexrl.config import REPO_ROOT, configure
from mapexrl.rl import logs, training

quick = profile == "quick"
out = Path(out or (REPO_ROOT / "work" / "quick" / "policies" / "motion_primitive" if quick else POLICY_ROOT / "motion_primitive"))
fig_dir = Path(fig_dir or REPO_ROOT / "figures")
if from_scratch and out.exists():
    shutil.rmtree(out)
t = time.perf_counter()
training.train_ppo(out, cfg=replace(training.PROFILES["ppo"][profile], seed=seed), data_dir=data,
                   env_cfg=configure(budget=budget, data=data))
print(f"this run: {time.perf_counter() - t:.1f} s; weights in {out}")

# %%
# every scalar SB3 logged, from the TensorBoard files of all invocations (a resumed run included)
log = logs.training_log(out)
path = viz.draw_training_log(log, fig_dir / f"training_motion_primitive{'_quick' if quick else ''}.png",
                             "PPO training, motion primitives", "shaping reward (new cells - collisions)",
                             decisions=False)
display(Image(filename=str(path)))
rew = log[log.tag == "rollout/ep_rew_mean"]
print(f"{len(rew)} logged points up to step {rew.step.max()}; last mean episode reward {rew.value.iloc[-1]:.1f}"
      if len(rew) else "no training episode finished within the logged steps (a very short run): no reward curve")
