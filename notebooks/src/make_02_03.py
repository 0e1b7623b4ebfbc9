import nbformat as nbf


def params_cell(text):
    c = nbf.v4.new_code_cell(text)
    c.metadata["tags"] = ["parameters"]
    return c


def write(cells, path):
    nb = nbf.v4.new_notebook()
    nb.cells = cells
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    nbf.write(nb, path)


curve = '''import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from mapexrl.viz import save

# every scalar SB3 logged, from the TensorBoard files of all invocations (a resumed run included)
log = logs.training_log(out_dir)
rew = log[log.tag == "rollout/ep_rew_mean"]
second = next((t for t in ("train/ent_coef", "train/entropy_loss") if (log.tag == t).any()), None)
fig, axes = plt.subplots(1, 2 if second else 1, figsize=(10 if second else 6, 3.5), squeeze=False)
ax = axes[0, 0]
for k, g in rew.groupby("invocation"):
    ax.plot(g.step, g.value, "-", lw=1.5, color="C0", label="mean episode reward (last 100)" if k == 0 else None)
for s0 in rew.groupby("invocation").step.min().iloc[1:]:
    ax.axvline(s0, color="0.6", ls=":", lw=1)
ax.set_xlabel("environment steps" + (" (decisions)" if variant != "motion_primitive" else ""))
ax.set_ylabel(REWARD_LABEL)
ax.set_title(TITLE + (f" ({rew.invocation.nunique()} invocations: dotted = resumed)" if rew.invocation.nunique() > 1 else ""), fontsize=9)
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
if second:
    g = log[log.tag == second]
    axes[0, 1].plot(g.step, g.value, color="C1")
    axes[0, 1].set_xlabel("environment steps")
    axes[0, 1].set_title(second, fontsize=9)
    axes[0, 1].grid(alpha=0.3)
path = save(fig, fig_dir / f"{FIG_NAME}{'_quick' if quick else ''}.png")
display(Image(filename=str(path)))
if len(rew):
    print(f"{len(rew)} logged points up to step {rew.step.max()}; last mean episode reward {rew.value.iloc[-1]:.1f}")
else:
    print("no training episode finished within the logged steps (a very short run): no reward curve")'''

write([
    nbf.v4.new_markdown_cell("""# 02 · Train MapExRL (SAC) or the No-Pred ablation

SAC from Stable-Baselines3 with the paper's hyper-parameters (SPEC §8) on the frontier environment of the training maps, random starts, B = 500. `variant="mapexrl"` uses the ensemble's predicted map and prediction scores; `variant="no_pred"` the observed map and no prediction scores. Checkpoints (with the replay buffer) every 500 decisions; rerunning resumes. TensorBoard and CSV logs go to the run folder."""),
    params_cell('''# Parameters (papermill)
variant = "mapexrl"  # mapexrl or no_pred
profile = "paper"  # quick or paper
seed = 0  # seed of SAC and of the environment
out_dir = None  # run folder (None: weights/policies/<variant>, or work/quick/policies/<variant> for quick)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
from_scratch = False  # delete the run folder first'''),
    nbf.v4.new_code_cell('''import shutil
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

from mapexrl.artifacts import POLICY_ROOT
from mapexrl.rl import logs, training
from mapexrl.config import REPO_ROOT

quick = profile == "quick"
out_dir = Path(out_dir or (REPO_ROOT / "work" / "quick" / "policies" / variant if quick else POLICY_ROOT / variant))
fig_dir = Path(fig_dir or REPO_ROOT / "figures")
if from_scratch and out_dir.exists():
    shutil.rmtree(out_dir)
cfg = replace(training.PROFILES["sac"][profile], seed=seed)
t = time.perf_counter()
training.train_sac(out_dir, variant=variant, cfg=cfg, data_dir=data_dir)
print(f"this run: {time.perf_counter() - t:.1f} s; weights in {out_dir}")'''),
    nbf.v4.new_code_cell('REWARD_LABEL = "reward (paper form)"\nTITLE = f"SAC training, {variant}"\nFIG_NAME = f"training_{variant}"\n' + curve),
], "notebooks/02_train_mapexrl.ipynb")

write([
    nbf.v4.new_markdown_cell("""# 03 · Train the RL Motion Primitive baseline (PPO)

PPO from Stable-Baselines3 on the motion-primitive environment (8 compass moves of 0.6 m; reward for newly observed cells, penalty on collisions), the same number of environment steps as SAC's decision steps. Checkpoints every 1000 steps; rerunning resumes."""),
    params_cell('''# Parameters (papermill)
profile = "paper"  # quick or paper
seed = 0  # seed of PPO and of the environment
out_dir = None  # run folder (None: weights/policies/motion_primitive, or under work/quick for quick)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
from_scratch = False  # delete the run folder first'''),
    nbf.v4.new_code_cell('''import shutil
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

from mapexrl.artifacts import POLICY_ROOT
from mapexrl.rl import logs, training
from mapexrl.config import REPO_ROOT

quick = profile == "quick"
out_dir = Path(out_dir or (REPO_ROOT / "work" / "quick" / "policies" / "motion_primitive" if quick else POLICY_ROOT / "motion_primitive"))
fig_dir = Path(fig_dir or REPO_ROOT / "figures")
if from_scratch and out_dir.exists():
    shutil.rmtree(out_dir)
cfg = replace(training.PROFILES["ppo"][profile], seed=seed)
t = time.perf_counter()
training.train_ppo(out_dir, cfg=cfg, data_dir=data_dir)
print(f"this run: {time.perf_counter() - t:.1f} s; weights in {out_dir}")'''),
    nbf.v4.new_code_cell('variant = "motion_primitive"\nREWARD_LABEL = "shaping reward (new cells - collisions)"\nTITLE = "PPO training, motion primitives"\nFIG_NAME = "training_motion_primitive"\n' + curve),
], "notebooks/03_train_motion_primitive.ipynb")
