"""Writes notebooks/04_evaluate.ipynb (run from the repository root)."""
import nbformat as nbf


def params_cell(text):
    c = nbf.v4.new_code_cell(text)
    c.metadata["tags"] = ["parameters"]
    return c


cells = [
    nbf.v4.new_markdown_cell("""# 04 · Evaluate the six methods (Table II, IoU curves, Fig. 6)

The 75 test episodes (5 test maps × 15 fixed starts, `mapexrl/data/eval_starts_v1.json`) for MapExRL, MapEx, MapExRL No-Pred, Random, Nearest and the RL Motion Primitive baseline, through the evaluation runner (`mapexrl.evaluation`, parallel workers, one file per finished episode: an interrupted run resumes). Then Table II in Markdown, CSV and LaTeX with the paper's numbers beside ours and the improvements the paper quotes, the IoU-versus-distance curves, and the six trajectories on Map 2 from one start (the paper's Fig. 6). Fig. 3 (the test maps) is drawn by notebook 00.

Episodes already in the episodes folder are reused; `reevaluate=True` deletes them and runs all again."""),
    params_cell('''# Parameters (papermill)
profile = "paper"  # quick or paper
seed = 0  # unused: the episodes' seeds are fixed by the evaluation protocol (episode_seed)
episode_seed = None  # None: the protocol's seed (mapexrl.evaluation.STARTS_SEED)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
results_dir = None  # folder for tables (None: the repository results folder)
eval_dir = None  # episodes folder (None: results/evaluation/ensemble; work/quick/evaluation for quick)
methods = "mapexrl,mapex,no_pred,random,nearest,motion_primitive"
starts_per_map = None  # None: 15 (paper) or 1 (quick)
jobs = -1  # worker processes (-1: all cores)
reevaluate = False  # delete the finished episodes first and run them all again
fig6_start = 0  # start index on Map 2 for the trajectory figure
from_scratch = False  # as reevaluate'''),
    nbf.v4.new_code_cell('''import json
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from mapexrl import evaluation, tables, viz
from mapexrl.config import REPO_ROOT
from mapexrl.pipeline import profile_setup
from mapexrl.sources import maps_for

setup = profile_setup(profile, methods)
quick, sfx, predictor, policy_dir = setup.quick, setup.sfx, setup.predictor, setup.policy_dir
methods, untrained, pred_label = list(setup.methods), setup.untrained, setup.pred_label
fig_dir = Path(fig_dir or REPO_ROOT / "figures")
results_dir = Path(results_dir or REPO_ROOT / "results")
eval_dir = Path(eval_dir or (REPO_ROOT / "work" / "quick" / "evaluation" if quick
                             else results_dir / "evaluation" / "ensemble"))
table_dir = results_dir / f"table2{sfx}"
n_starts = starts_per_map or (1 if quick else evaluation.STARTS_PER_MAP)
test = maps_for("test", data_dir)
labels = {m.map_id: m.paper_name or m.map_id for m in test.maps}  # as in Table II
names = tables.paper_results()["method_names"]
eval_label = str(eval_dir).replace(str(REPO_ROOT) + "/", "")
display(Markdown(f"**Maps:** {'KTH floor plans' if test.kth else '**GENERATED floor plans (no KTH data found): not comparable to the paper**'}; "
                 f"{n_starts} starts per map; predictor `{pred_label}`; episodes in `{eval_label}`"))'''),
    nbf.v4.new_markdown_cell("## Run the episodes"),
    nbf.v4.new_code_cell('''if (reevaluate or from_scratch) and eval_dir.exists():
    shutil.rmtree(eval_dir)
starts = evaluation.load_eval_starts(test.maps, n_starts)
seed_ = evaluation.STARTS_SEED if episode_seed is None else episode_seed
episodes = evaluation.episodes_for(methods, starts, seed=seed_)
spec = evaluation.RunSpec(out_dir=str(eval_dir), predictor=predictor, data_dir=data_dir,
                          code_version=evaluation.code_version(), kth=test.kth, policy_dir=policy_dir)
t = time.perf_counter()
keys = {e.key for e in episodes}
before = keys & evaluation.finished(eval_dir)
rows = evaluation.evaluate(episodes, spec, n_jobs=jobs)
wall = time.perf_counter() - t
rows = rows[[evaluation.row_key(r) in keys for r in rows.itertuples()]].copy()
rows["key"] = [evaluation.row_key(r) for r in rows.itertuples()]
print(f"{len(rows)} episodes ({len(keys - before)} of them new) in {wall:.1f} s")
rows.groupby("method")[["reward", "final_iou", "wall_time_s"]].mean().round(3)'''),
    nbf.v4.new_markdown_cell("## Table II"),
    nbf.v4.new_code_cell('''title = (f"{len(rows)} episodes ({n_starts} starts x {len(test.maps)} maps x {rows.method.nunique()} methods), "
         f"predictor '{pred_label}', {'KTH maps' if test.kth else 'GENERATED maps (no KTH data)'}")
order = [m for m in names if m in set(rows.method)] + sorted(set(rows.method) - set(names))
rows["method"] = pd.Categorical(rows["method"], order, ordered=True)
rows = rows.sort_values(["method", "map", "start_index"])
rows["method"] = rows["method"].astype(str)
paths = tables.write_table2(rows, table_dir, title)
summary = tables.summarise(rows)
(table_dir / "table2.tex").write_text(tables.latex_table2(summary))
imp = tables.improvements(summary, every_method=True)
imp.to_csv(table_dir / "improvements.csv", index=False)
rank = tables.ranking(summary)
rank.to_csv(table_dir / "ranking.csv", index=False)
(table_dir / "command.txt").write_text(
    f"notebooks/04_evaluate.ipynb via papermill (./reproduce.sh, profile {profile}); executed copy in "
    f"results/notebooks/04_evaluate{sfx}.ipynb\\nepisodes: {eval_dir.relative_to(REPO_ROOT) if eval_dir.is_relative_to(REPO_ROOT) else eval_dir} "
    f"(config.json there), predictor {pred_label}, policies {policy_dir or 'weights/policies'}\\n"
    f"wall time of the evaluation call: {wall:.1f} s\\ncode version: {spec.code_version}\\n")
if untrained:
    note = ("\\n\\nNot in this table (no trained policy yet): "
            + ", ".join(names.get(m, m) for m in untrained) + ".\\n")
    paths["md"].write_text(paths["md"].read_text() + note)
display(Markdown(paths["md"].read_text()))
display(Markdown("**Ranking by combined reward** (ours beside the paper's)\\n\\n" + tables.df_to_markdown(rank, digits=0, index=False)))'''),
    nbf.v4.new_markdown_cell("## IoU versus distance travelled"),
    nbf.v4.new_code_cell('''budget = int(json.loads((eval_dir / "config.json").read_text())["config"]["episode"]["budget_steps"])
max_d = float(rows["distance_m"].max())
grid_m = np.linspace(0.0, max(max_d, 1.0), 121)
curves = viz.iou_distance_table(rows, lambda k: evaluation.load_episode(eval_dir, k), grid_m)
curves.to_csv(table_dir / "iou_vs_distance.csv")
p = viz.draw_iou_vs_distance(curves, fig_dir / f"iou_vs_distance{sfx}.png", labels, names)
display(Image(filename=str(p)))'''),
    nbf.v4.new_markdown_cell("## The six methods on Map 2 from one start (paper Fig. 6)"),
    nbf.v4.new_code_cell('''m2 = test.maps[1]
i = min(fig6_start, n_starts - 1)
items = []
for method in order:
    r = rows[(rows.method == method) & (rows["map"] == m2.map_id) & (rows.start_index == i)]
    if len(r):
        r = r.iloc[0]
        traj = evaluation.load_episode(eval_dir, r.key)["trajectory"]
        items.append((f"{names.get(method, method)}: reward {r.reward:.0f}, IoU {r.final_iou:.2f}", traj))
p = viz.draw_trajectories(m2, items, fig_dir / f"trajectories_map2{sfx}.png")
display(Image(filename=str(p)))'''),
    nbf.v4.new_markdown_cell("## The test maps (paper Fig. 3, drawn by notebook 00)"),
    nbf.v4.new_code_cell('''p = fig_dir / f"test_maps{sfx}.png"
display(Image(filename=str(p)) if p.exists() else Markdown("run notebooks/00_maps.ipynb first"))'''),
]
nb = nbf.v4.new_notebook()
nb.cells = cells
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nb.metadata["language_info"] = {"name": "python"}
nbf.write(nb, "notebooks/04_evaluate.ipynb")
