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
# # 04 · Evaluate the methods (Table II, IoU curves, Fig. 6)
#
# The 75 test episodes (5 test maps × 15 fixed starts, `mapexrl/data/eval_starts_v1.json`) for the paper's six methods (MapExRL, MapEx, MapExRL No-Pred, Random, Nearest, the RL Motion Primitive baseline), five rule planners that are not in the paper (`utility_greedy`, `prediction_greedy`, `random_utility_top_n`, and the lookahead rules `lookahead_optimistic_1` / `lookahead_predicted_1`, which drive to each frontier in an imagined building first), and the successors of issue 15 (MapExRL+, No-Pred+ and their lookahead forms), through the evaluation runner (`mapexrl.evaluation.run_protocol`: parallel workers, one file per finished episode, an interrupted run resumes). Then Table II in Markdown, CSV and LaTeX with the paper's numbers beside ours and the improvements the paper quotes (`mapexrl.tables.build_table2`), the IoU-versus-distance curves, and the paper's six methods on Map 2 from one start (Fig. 6). Fig. 3 (the test maps) is drawn by notebook 00.
#
# Episodes already in the episodes folder are reused; `reevaluate=True` deletes them and runs all again. The parameters are those of `python -m mapexrl evaluate`.

# %% tags=["parameters"]
# Parameters (papermill; the names of `python -m mapexrl evaluate`)
profile = "paper"  # quick or paper
methods = "mapexrl,mapex,no_pred,random,nearest,motion_primitive,utility_greedy,prediction_greedy,random_utility_top_n,lookahead_optimistic_1,lookahead_predicted_1,mapexrl_plus,no_pred_plus,mapexrl_plus_lookahead,no_pred_plus_lookahead"  # the successors (issue 15) are left out, with a warning, where untrained
data = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
starts = None  # starts per map (None: 15, or 1 for the quick profile)
seed = None  # seed of drawn starts and of the episodes (None: the protocol's)
budget = None  # B: steps per episode (None: the paper's 500; the quick profile's 200, mapexrl.pipeline.QUICK_BUDGET)
top_n = None  # N: frontier slots (None: the paper's 10; the trained policies fix it)
out = None  # episodes folder (None: the run's, mapexrl.pipeline.stage_paths: results/evaluation/ensemble on the KTH maps; work/quick/evaluation for quick)
jobs = -1  # worker processes (-1: all cores)
fig_dir = None  # folder for figures (None: the run's: figures/ on the KTH maps)
results_dir = None  # folder for tables (None: the run's: results/ on the KTH maps)
reevaluate = False  # delete the finished episodes first and run them all again
fig6_start = 0  # start index on Map 2 for the trajectory figure
from_scratch = False  # as reevaluate

# %%
import shutil
from pathlib import Path

import numpy as np
from IPython.display import Image, Markdown, display

from mapexrl import evaluation, tables, viz
from mapexrl.config import configure
from mapexrl.pipeline import profile_setup
from mapexrl.sources import maps_for

setup = profile_setup(profile, methods, data)  # where this run writes (other maps than KTH: under work/generated/)
paths, sfx = setup.paths, setup.sfx
fig_dir = Path(fig_dir or paths.figures)
results_dir = Path(results_dir or paths.results)
out = Path(out or paths.episodes)
table_dir = results_dir / f"table2{sfx}"
cfg = configure(starts=starts or (1 if setup.quick else None), seed=seed, budget=budget or paths.budget, top_n=top_n, data=data)
test = maps_for("test", data)
names = tables.method_names()
display(Markdown(f"**Maps:** {'KTH floor plans' if test.kth else '**GENERATED floor plans (no KTH data found): not comparable to the paper**'}; "
                 f"{cfg.evaluation.starts} starts per map; predictor `{setup.pred_label}`; episodes in `{paths.rel(out)}`"))

# %% [markdown]
# ## Run the episodes

# %%
if (reevaluate or from_scratch) and out.exists():
    shutil.rmtree(out)
before = evaluation.finished(out)
# replace=True: finished episodes of another run (other weights, config or library) are run again
rows, wall = evaluation.run_protocol(setup.methods, test.maps, out, setup.predictor, cfg, kth=test.kth,
                                     policy_dir=setup.policy_dir, n_jobs=jobs, replace=True)
n_run = rows.attrs["n_run"]
print(f"{len(rows)} episodes ({n_run} of them run now) in {wall:.1f} s")
rows.groupby("method")[["reward", "final_iou", "wall_time_s"]].mean().round(3)

# %% [markdown]
# ## Table II

# %%
title = (f"{len(rows)} episodes ({cfg.evaluation.starts} starts x {len(test.maps)} maps x {rows.method.nunique()} methods), "
         f"predictor '{setup.pred_label}', {'KTH maps' if test.kth else 'GENERATED maps (no KTH data)'}")
table = tables.build_table2(rows, table_dir, title, untrained=setup.untrained, paper=test.kth)
rows = table["rows"]  # in Table II order
# provenance: a call that ran no episode keeps the record of the run that did
evaluation.log_invocation(
    table_dir / "command.txt",
    f"notebooks/04_evaluate.ipynb via papermill (./reproduce.sh, profile {profile}); executed copy in "
    f"{paths.rel(paths.executed('04_evaluate'))}; episodes in {paths.rel(out)} "
    f"(config.json there), predictor {setup.pred_label}, policies {setup.policy_dir or 'weights/policies'}",
    n_run, len(rows), wall)
display(Markdown(table["md"].read_text()))
display(Markdown("**Ranking by combined reward** (ours beside the paper's)\n\n" + tables.df_to_markdown(table["ranking"], digits=0, index=False)))

# %% [markdown]
# ## IoU versus distance travelled

# %%
grid_m = np.linspace(0.0, max(float(rows["distance_m"].max()), 1.0), 121)
curves = viz.iou_distance_table(rows, lambda k: evaluation.load_episode(out, k), grid_m)
curves.to_csv(table_dir / "iou_vs_distance.csv")
labels = {m.map_id: m.paper_name or m.map_id for m in test.maps}  # as in Table II
display(Image(filename=str(viz.draw_iou_vs_distance(curves, fig_dir / f"iou_vs_distance{sfx}.png", labels, names))))

# %% [markdown]
# ## The paper's six methods on Map 2 from one start (paper Fig. 6)

# %%
paper_methods = [m for m in tables.table2_order(rows.method) if m in tables.paper_results()["method_names"]]
items = viz.trajectory_items(rows, test.maps[1].map_id, min(fig6_start, cfg.evaluation.starts - 1), paper_methods,
                             lambda k: evaluation.load_episode(out, k), names)
display(Image(filename=str(viz.draw_trajectories(test.maps[1], items, fig_dir / f"trajectories_map2{sfx}.png"))))

# %% [markdown]
# ## The test maps (paper Fig. 3, drawn by notebook 00)

# %%
p = fig_dir / f"test_maps{sfx}.png"
display(Image(filename=str(p)) if p.exists() else Markdown("run notebooks/00_maps.ipynb first"))
