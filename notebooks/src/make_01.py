import nbformat as nbf
nb = nbf.v4.new_notebook()
C = []
C.append(nbf.v4.new_markdown_cell("""# 01 · Train the map predictor ensemble

Three compact U-Nets (0.2 m/cell, dilated bottleneck) trained on CPU on snapshots of simulated exploration of the *training* maps plus generated floor plans, each member on a different subset (`mapexrl.prediction`). Then: loss curves, quality on the test maps versus coverage (against the observed map alone and a wall-thickening baseline), the variance's AUROC, and a gallery.

Profiles: `quick` (tiny, minutes) and `paper` (the committed weights). Training resumes from checkpoints; a finished ensemble is not retrained."""))
p = nbf.v4.new_code_cell("""# Parameters (papermill)
profile = "paper"  # quick or paper
seed = 0  # seed of data generation and training
out_dir = None  # weights folder (None: weights/predictor for paper, work/quick/predictor for quick)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
results_dir = None  # folder for tables (None: the repository results folder)
from_scratch = False  # delete the weights folder first and retrain""")
p.metadata["tags"] = ["parameters"]
C.append(p)
C.append(nbf.v4.new_code_cell("""import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from mapexrl import evaluation, sources
from mapexrl.tables import df_to_markdown
from mapexrl.config import REPO_ROOT
from mapexrl.prediction import figures, quality
from mapexrl.prediction.ensemble import EnsemblePredictor, train_ensemble

quick = profile == "quick"
out_dir = Path(out_dir or (REPO_ROOT / "work" / "quick" / "predictor" if quick else REPO_ROOT / "weights" / "predictor"))
fig_dir = Path(fig_dir or REPO_ROOT / "figures")
results_dir = Path(results_dir or REPO_ROOT / "results") / "predictor"
results_dir.mkdir(parents=True, exist_ok=True)
print("weights:", out_dir)"""))
C.append(nbf.v4.new_markdown_cell("## Training (resumable)"))
C.append(nbf.v4.new_code_cell("""import shutil
if from_scratch and out_dir.exists():
    shutil.rmtree(out_dir)
t = time.perf_counter()
train_ensemble(out_dir, profile=profile, seed=seed, data_dir=data_dir)
manifest = json.loads((out_dir / "manifest.json").read_text())
print(f"this run: {time.perf_counter() - t:.1f} s")
display(Markdown(f"**{manifest['n_snapshots']} snapshots**; data generation {manifest['data_time_s']} s, "
                 f"training of {len(manifest['members'])} members {manifest['train_time_s']} s "
                 f"(as recorded when the ensemble was built)"))
pd.DataFrame([{"member": m["dir"], "KTH maps": ", ".join(m["kth_maps"]), "generated plans": len(m["generated_seeds"])}
              for m in manifest["members"]])"""))
C.append(nbf.v4.new_code_cell("""display(Image(filename=str(figures.loss_curves(out_dir, fig_dir / ("predictor_loss_quick.png" if quick else "predictor_loss.png")))))"""))
C.append(nbf.v4.new_markdown_cell("## Quality on the test maps"))
C.append(nbf.v4.new_code_cell("""test = sources.maps_for("test", data_dir)
starts = evaluation.load_eval_starts(test.maps)
t = time.perf_counter()
snaps = quality.test_snapshots(test.maps, starts, n_starts=1 if quick else 3)
ensemble = EnsemblePredictor(out_dir)
q = quality.evaluate_quality(test.maps, snaps, {"ensemble": ensemble})
print(f"{len(snaps)} snapshots scored in {time.perf_counter() - t:.1f} s")
suffix = "_quick" if quick else ""
q.to_csv(results_dir / f"quality{suffix}.csv", index=False)
table = quality.quality_table(q)
(results_dir / f"quality{suffix}.md").write_text(df_to_markdown(table) + "\\n")
display(Image(filename=str(figures.quality_curves(q, fig_dir / f"predictor_quality{suffix}.png"))))
table.round(3)"""))
C.append(nbf.v4.new_markdown_cell("## Gallery: observed / mean / variance / ground truth"))
C.append(nbf.v4.new_code_cell("""items = []
for m in test.maps[:3] if quick else test.maps:
    s = [x for x in snaps if x["map"] == m.map_id and x["level"] == 0.4][:1]
    if s:
        mean, var = ensemble.predict(s[0]["observed"])
        items.append((f"{m.paper_name or m.map_id} at {100 * s[0]['coverage']:.0f} %", s[0]["observed"], mean, var, m.ground_truth))
display(Image(filename=str(figures.gallery(items, fig_dir / f"predictor_gallery{suffix}.png"))))"""))
nb.cells = C
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nb.metadata["language_info"] = {"name": "python"}
nbf.write(nb, "notebooks/01_train_predictor.ipynb")
