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
# # 00 · Maps
#
# The floor plans every later notebook runs on: the fixed split of the 14 KTH maps (test maps = the paper's Map 1–5, Fig. 3), and the procedural floor-plan generator next to real plans.
#
# Without KTH data (`MAPEXRL_DATA` unset and no `../shared/data/kth_test_maps`), this notebook — like the whole pipeline — runs on generated floor plans and says so.

# %% tags=["parameters"]
# Parameters (papermill)
profile = "paper"  # quick: outputs get a _quick suffix
data = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
seed = 0  # seed of the generated plans of the gallery
fig_dir = None  # folder for figures (None: the run's, mapexrl.pipeline.stage_paths: figures/ on the KTH maps)
results_dir = None  # folder for tables (None: the run's, mapexrl.pipeline.stage_paths: results/ on the KTH maps)
from_scratch = False  # nothing to retrain here

# %%
from pathlib import Path

from IPython.display import Image, Markdown, display

from mapexrl import sources, viz
from mapexrl.pipeline import stage_paths

paths = stage_paths(profile, data)  # where this run writes (other maps than KTH: under work/generated/)
fig_dir = Path(fig_dir or paths.figures)
sfx = paths.suffix  # quick-profile outputs stay apart
results_dir = Path(results_dir or paths.results)
test = sources.maps_for("test", data)
train = sources.maps_for("train", data)
display(Markdown(f"**Maps from:** `{test.origin}` — {'KTH floor plans' if test.kth else '**generated floor plans (no KTH data found)**'}"))

# %% [markdown]
# ## The test maps (paper Fig. 3)

# %%
display(Image(filename=str(viz.draw_test_maps(test.maps, fig_dir / f"test_maps{sfx}.png"))))

# %% [markdown]
# ## The split

# %%
table = sources.map_table({"test": test.maps, "train": train.maps})
results_dir.mkdir(parents=True, exist_ok=True)
table.to_csv(results_dir / f"maps{sfx}.csv", index=False)
viz.draw_maps(test.maps + train.maps, fig_dir / f"all_maps{sfx}.png", dict(zip(table["map"], "(" + table["split"] + ")")))
table

# %% [markdown]
# ## Generated floor plans next to real ones

# %%
real = sources.size_quartiles(test.maps + train.maps) if test.kth else []
generated = sources.gallery_plans(seed=seed + 500)
display(Image(filename=str(viz.draw_gallery(real, generated, fig_dir / f"generated_gallery{sfx}.png"))))
