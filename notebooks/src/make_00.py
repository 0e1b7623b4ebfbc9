import nbformat as nbf
nb = nbf.v4.new_notebook()
cells = []
cells.append(nbf.v4.new_markdown_cell("""# 00 · Maps

The floor plans every later notebook runs on: the fixed split of the 14 KTH maps (test maps = the paper's Map 1–5, Fig. 3), and the procedural floor-plan generator next to real plans.

Without KTH data (`MAPEXRL_DATA` unset and no `../shared/data/kth_test_maps`), this notebook — like the whole pipeline — runs on generated floor plans and says so."""))
p = nbf.v4.new_code_cell("""# Parameters (papermill)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
results_dir = None  # folder for tables (None: the repository results folder)
profile = "paper"    # quick: outputs get a _quick suffix
seed = 0
from_scratch = False  # nothing to retrain here""")
p.metadata["tags"] = ["parameters"]
cells.append(p)
cells.append(nbf.v4.new_code_cell("""from pathlib import Path

import pandas as pd
from IPython.display import Image, Markdown, display

from mapexrl import maps, sources, viz
from mapexrl.config import REPO_ROOT
from mapexrl.generator import generate_floor_plan

fig_dir = Path(fig_dir or REPO_ROOT / "figures")
sfx = "_quick" if profile == "quick" else ""  # quick-profile outputs stay apart
results_dir = Path(results_dir or REPO_ROOT / "results")
test = sources.maps_for("test", data_dir)
train = sources.maps_for("train", data_dir)
display(Markdown(f"**Maps from:** `{test.origin}` — {'KTH floor plans' if test.kth else '**generated floor plans (no KTH data found)**'}"))"""))
cells.append(nbf.v4.new_markdown_cell("## The test maps (paper Fig. 3)"))
cells.append(nbf.v4.new_code_cell("""display(Image(filename=str(viz.draw_test_maps(test.maps, fig_dir / f"test_maps{sfx}.png"))))"""))
cells.append(nbf.v4.new_markdown_cell("## The split"))
cells.append(nbf.v4.new_code_cell("""rows = []
for split, ms in (("test", test.maps), ("train", train.maps)):
    for m in ms:
        rows.append({"map": m.map_id, "split": split, "paper name": m.paper_name or "",
                     "building": maps.building_of(m.map_id) or "", "height m": round(m.size_m[0], 1),
                     "width m": round(m.size_m[1], 1), "rooms": int(m.valid_space.max()),
                     "room area m2": round(float(m.rooms.sum()) * m.resolution_m ** 2),
                     "start cells": int(maps.start_candidates(m).sum())})
table = pd.DataFrame(rows)
results_dir.mkdir(parents=True, exist_ok=True)
table.to_csv(results_dir / f"maps{sfx}.csv", index=False)
labels = {m.map_id: f"({s})" for s, ms in (("test", test.maps), ("train", train.maps)) for m in ms}
viz.draw_maps(test.maps + train.maps, fig_dir / f"all_maps{sfx}.png", labels)
table"""))
cells.append(nbf.v4.new_markdown_cell("## Generated floor plans next to real ones"))
cells.append(nbf.v4.new_code_cell("""sizes = [(13, 40), (22, 60), (30, 103), (44, 133)]
generated = []
for i, (h, w) in enumerate(sizes):
    plan = generate_floor_plan(seed + 500 + i, height_m=h, width_m=w)
    generated.append(maps.map_from_raw(plan.map_id, plan.occ_map, plan.valid_space))
real = sorted(test.maps + train.maps, key=lambda m: m.shape[0] * m.shape[1])
real = [real[0], real[len(real) // 3], real[2 * len(real) // 3], real[-1]] if test.kth else []
display(Image(filename=str(viz.draw_gallery(real, generated, fig_dir / f"generated_gallery{sfx}.png"))))"""))
nb.cells = cells
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nb.metadata["language_info"] = {"name": "python"}
nbf.write(nb, "notebooks/00_maps.ipynb")
