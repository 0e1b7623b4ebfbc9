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
# # 01 · Train the map predictor ensemble
#
# Three compact U-Nets (0.2 m/cell, dilated bottleneck) trained on CPU on snapshots of simulated exploration of the *training* maps plus generated floor plans, each member on a different subset (`mapexrl.prediction`). Then: loss curves, quality on the test maps versus coverage (against the observed map alone and a wall-thickening baseline), the variance's AUROC, and a gallery.
#
# Profiles: `quick` (tiny, minutes) and `paper` (the committed weights). Training resumes from checkpoints; a finished ensemble is not retrained.

# %% tags=["parameters"]
# Parameters (papermill)
profile = "paper"  # quick or paper
seed = 0  # seed of data generation and training
out = None  # weights folder (None: the run's, mapexrl.pipeline.stage_paths: weights/predictor on the KTH maps, work/quick/predictor for quick)
data = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the run's: figures/ on the KTH maps)
results_dir = None  # folder for tables (None: the run's: results/ on the KTH maps)
from_scratch = False  # delete the weights folder first and retrain

# %%
import json
import shutil
import time
from pathlib import Path

import pandas as pd
from IPython.display import Image, Markdown, display

from mapexrl import sources, starts
from mapexrl.pipeline import stage_paths
from mapexrl.prediction import figures, quality
from mapexrl.prediction.ensemble import EnsemblePredictor, train_ensemble
from mapexrl.tables import df_to_markdown

paths = stage_paths(profile, data)  # where this run writes (other maps than KTH: under work/generated/)
quick, sfx = paths.quick, paths.suffix
out = Path(out or paths.weights / "predictor")
fig_dir = Path(fig_dir or paths.figures)
results_dir = Path(results_dir or paths.results) / "predictor"
results_dir.mkdir(parents=True, exist_ok=True)
print("weights:", out)

# %% [markdown]
# ## Training (resumable)

# %%
if from_scratch and out.exists():
    shutil.rmtree(out)
t = time.perf_counter()
train_ensemble(out, profile=profile, seed=seed, data_dir=data)
manifest = json.loads((out / "manifest.json").read_text())
print(f"this run: {time.perf_counter() - t:.1f} s")
display(Markdown(f"**{manifest['n_snapshots']} snapshots**; data generation {manifest['data_time_s']} s, "
                 f"training of {len(manifest['members'])} members {manifest['train_time_s']} s "
                 f"(as recorded when the ensemble was built)"))
pd.DataFrame([{"member": m["dir"], "KTH maps": ", ".join(m["kth_maps"]), "generated plans": len(m["generated_seeds"])}
              for m in manifest["members"]])

# %%
display(Image(filename=str(figures.loss_curves(out, fig_dir / f"predictor_loss{sfx}.png"))))

# %% [markdown]
# ## Quality on the test maps

# %%
test = sources.maps_for("test", data)
t = time.perf_counter()
snaps = quality.test_snapshots(test.maps, starts.load_eval_starts(test.maps), n_starts=1 if quick else 3)
ensemble = EnsemblePredictor(out)
q = quality.evaluate_quality(test.maps, snaps, {"ensemble": ensemble})
print(f"{len(snaps)} snapshots scored in {time.perf_counter() - t:.1f} s")
q.to_csv(results_dir / f"quality{sfx}.csv", index=False)
table = quality.quality_table(q)
(results_dir / f"quality{sfx}.md").write_text(df_to_markdown(table) + "\n")
display(Image(filename=str(figures.quality_curves(q, fig_dir / f"predictor_quality{sfx}.png"))))
table.round(3)

# %% [markdown]
# ## Gallery: observed / mean / variance / ground truth

# %%
shown = test.maps[:3] if quick else test.maps
display(Image(filename=str(figures.snapshot_gallery(shown, snaps, ensemble, fig_dir / f"predictor_gallery{sfx}.png"))))
