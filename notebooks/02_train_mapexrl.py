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
# # 02 · Train MapExRL (SAC) or the No-Pred ablation
#
# SAC from Stable-Baselines3 with the paper's hyper-parameters (SPEC §8) on the frontier environment of the training maps, random starts, B = 500. `variant="mapexrl"` uses the ensemble's predicted map and prediction scores; `variant="no_pred"` the observed map and no prediction scores. Checkpoints (with the replay buffer) every 500 decisions; rerunning resumes. TensorBoard and CSV logs go to the run folder.

# %% tags=["parameters"]
# Parameters (papermill; the names of `python -m mapexrl train`)
variant = "mapexrl"  # mapexrl or no_pred
profile = "paper"  # quick or paper
seed = 0  # seed of SAC and of the environment
budget = None  # B: steps per episode (None: the paper's 500)
top_n = None  # N: frontier slots (None: the paper's 10)
out = None  # run folder (None: the run's, mapexrl.pipeline.stage_paths: weights/policies/<variant> on the KTH maps, work/quick/policies/<variant> for quick)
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
out = Path(out or paths.policies / variant)
fig_dir = Path(fig_dir or paths.figures)
if from_scratch and out.exists():
    shutil.rmtree(out)
env_cfg = configure(budget=budget, top_n=top_n, data=data)
cfg = training.PROFILES["sac"][profile]
cfg = replace(cfg, seed=seed, predictor=paths.own_predictor(cfg.predictor))  # the run's ensemble
t = time.perf_counter()
training.train_sac(out, variant=variant, cfg=cfg, data_dir=data, env_cfg=env_cfg)
print(f"this run: {time.perf_counter() - t:.1f} s; weights in {out}")

# %%
# every scalar SB3 logged, from the TensorBoard files of all invocations (a resumed run included)
log = logs.training_log(out)
path = viz.draw_training_log(log, fig_dir / f"training_{variant}{paths.suffix}.png",
                             f"SAC training, {variant}", "reward (paper form)")
display(Image(filename=str(path)))
rew = log[log.tag == "rollout/ep_rew_mean"]
print(f"{len(rew)} logged points up to step {rew.step.max()}; last mean episode reward {rew.value.iloc[-1]:.1f}"
      if len(rew) else "no training episode finished within the logged steps (a very short run): no reward curve")
