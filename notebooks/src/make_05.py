"""Writes notebooks/05_user_study.ipynb (run from the repository root)."""
import nbformat as nbf


def params_cell(text):
    c = nbf.v4.new_code_cell(text)
    c.metadata["tags"] = ["parameters"]
    return c


cells = [
    nbf.v4.new_markdown_cell("""# 05 · The user study: protocol, Table I, Fig. 4 and the playable interface

The paper's user study (section III; SPEC §10) on Maps 1, 2 and 4: one set of starts for rounds 1 & 2 and another for round 3 (`mapexrl/data/user_study_starts_v1.json`, 5 starts per set and map: the paper changed the starts every three of its 13 participants). MapEx and MapExRL play every start once (both are deterministic), scored with the study reward IoU × 1000 + B_r. The human rows of Table I are the paper's, **quoted, not rerun**; sessions played with the interface below and saved under `results/user_study/sessions/` appear as new human rows.

**To play:** run this notebook in JupyterLab with `interactive = True` (or run the last cell yourself): pick the next frontier with its numbered orange button; the robot drives there and the maps update; the episode ends at 95 % IoU, when the budget is spent or when no frontier is left, and is saved."""),
    params_cell('''# Parameters (papermill)
profile = "paper"  # quick or paper
seed = 0  # unused: the study starts are fixed (mapexrl/data/user_study_starts_v1.json)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the repository figures folder)
results_dir = None  # folder for tables (None: the repository results folder)
sessions_dir = None  # saved human sessions (None: results/user_study/sessions)
methods = "mapex,mapexrl"
starts_per_set = None  # None: 5 (paper) or 1 (quick)
jobs = -1  # worker processes (-1: all cores)
reevaluate = False  # delete the finished study episodes and run them again
interactive = False  # show the playable interface at the end
participant = "anonymous"  # recorded with a played session
from_scratch = False  # as reevaluate'''),
    nbf.v4.new_code_cell('''import json
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from mapexrl import evaluation, tables, user_study as us, viz
from mapexrl.config import REPO_ROOT
from mapexrl.pipeline import profile_setup
from mapexrl.registry import make_predictor
from mapexrl.sources import maps_for

setup = profile_setup(profile, methods)
quick, sfx, predictor, policy_dir = setup.quick, setup.sfx, setup.predictor, setup.policy_dir
methods, pred_label = list(setup.methods), setup.pred_label
fig_dir = Path(fig_dir or REPO_ROOT / "figures")
results_dir = Path(results_dir or REPO_ROOT / "results")
out_dir = results_dir / f"user_study{sfx}"
sessions_dir = Path(sessions_dir or us.SESSIONS_DIR)
n = starts_per_set or (1 if quick else us.GROUPS)
test = maps_for("test", data_dir)
smaps = us.study_maps(test.maps)
labels = {m.map_id: label for m, label in smaps}
starts = us.load_study_starts([m for m, _ in smaps], groups=n)
display(Markdown(f"**Maps:** {'KTH floor plans' if test.kth else '**GENERATED floor plans (no KTH data found): not comparable to the paper**'}; "
                 f"study maps {', '.join(f'{l} ({i})' for i, l in labels.items())}; {n} starts per set"))
pd.DataFrame([{"set": s, "map": labels[k], "starts (row, col)": [tuple(map(int, c)) for c in v]}
              for s, d in starts.items() for k, v in d.items()])'''),
    nbf.v4.new_markdown_cell("## MapEx and MapExRL from the study starts"),
    nbf.v4.new_code_cell('''if (reevaluate or from_scratch) and out_dir.exists():
    for name in us.SET_LABEL:
        shutil.rmtree(out_dir / f"episodes_{name}", ignore_errors=True)
t = time.perf_counter()
parts, folders = [], {}
for name, eps in us.study_episodes(methods, starts).items():
    folders[name] = out_dir / f"episodes_{name}"
    spec = evaluation.RunSpec(out_dir=str(folders[name]), predictor=predictor, data_dir=data_dir,
                              code_version=evaluation.code_version(), kth=test.kth, policy_dir=policy_dir)
    rows = evaluation.evaluate(eps, spec, n_jobs=jobs)
    keys = {e.key for e in eps}
    rows = rows[[evaluation.row_key(r) in keys for r in rows.itertuples()]]
    parts.append(us.table1_rows(rows, name, labels))
wall = time.perf_counter() - t
policy_rows = pd.concat(parts, ignore_index=True)
out_dir.mkdir(parents=True, exist_ok=True)
policy_rows.to_csv(out_dir / "policy_rows.csv", index=False)
print(f"{len(policy_rows)} study episodes in {wall:.1f} s")
policy_rows.groupby(["row", "map"])["reward_user_study"].mean().unstack().round(0)'''),
    nbf.v4.new_markdown_cell("## Table I"),
    nbf.v4.new_code_cell('''from mapexrl.config import Config
humans = us.load_sessions(sessions_dir, maps_=labels, predictor=pred_label, starts=starts,
                          budget=Config().episode.budget_steps, report=True)
rows1 = pd.concat([policy_rows[["row", "map", "reward_user_study"]], humans[["row", "map", "reward_user_study"]]],
                  ignore_index=True)
summary1 = tables.summarise_table1(rows1)
summary1.to_csv(out_dir / "table1.csv", index=False)
md = tables.markdown_table1(summary1)
head = (f"**Table I**: {len(policy_rows)} policy episodes ({n} starts per set and map), predictor '{pred_label}', "
        f"{'KTH maps' if test.kth else 'GENERATED maps (no KTH data)'}; {len(humans)} human session(s) recorded with our interface.\\n\\n")
(out_dir / "table1.md").write_text(head + md)
(out_dir / "command.txt").write_text(
    f"notebooks/05_user_study.ipynb via papermill (./reproduce.sh, profile {profile}); executed copy in "
    f"results/notebooks/05_user_study{sfx}.ipynb\\nstarts: mapexrl/data/user_study_starts_v{us.STARTS_VERSION}.json ({n} per set)\\n"
    f"predictor {pred_label}, policies {policy_dir or 'weights/policies'}\\nwall time of the study episodes: {wall:.1f} s\\n"
    f"code version: {evaluation.code_version()}\\n")
display(Markdown(head + md))'''),
    nbf.v4.new_markdown_cell("## Trajectories on Map 4 (paper Fig. 4)\n\nThe paper shows three participants and MapEx from one round-1 start; we draw MapEx, MapExRL and any human sessions saved for that start."),
    nbf.v4.new_code_cell('''m4 = [m for m, l in smaps if l == "Map 4"][0]
s0 = tuple(map(int, starts["rounds_1_2"][m4.map_id][0]))
items, colours = [], []
palette = {"mapex": "tab:blue", "mapexrl": "tab:red"}
for method in methods:
    r = policy_rows[(policy_rows.method == method) & (policy_rows.map_id == m4.map_id)
                    & (policy_rows.set == "rounds_1_2") & (policy_rows.start_index == 0)]
    if len(r):
        traj = evaluation.load_episode(folders["rounds_1_2"], r.key.iloc[0])["trajectory"]
        items.append((f"{tables.paper_results()['method_names'].get(method, method)}: {r.reward_user_study.iloc[0]:.0f}", traj))
        colours.append(palette.get(method, "k"))
human_colours = ["tab:green", "tab:orange", "tab:purple", "tab:olive", "tab:cyan", "tab:pink"]
for f in humans[humans.map_id == m4.map_id]["file"]:
    rec = json.loads((sessions_dir / f).read_text())
    if tuple(rec["start"]) == s0 and rec["round"] in (1, 2):
        items.append((f"{rec['participant']} (R{rec['round']}): {rec['reward_user_study']:.0f}", np.asarray(rec["trajectory"])))
        colours.append(human_colours[(len(colours) - len(methods)) % len(human_colours)])
p = viz.draw_trajectories(m4, items, fig_dir / f"user_study_map4{sfx}.png", ncols=1, colours=colours)
display(Image(filename=str(p)))'''),
    nbf.v4.new_markdown_cell("## The study interface (paper Fig. 2)\n\nA screenshot-like figure of the interface after three MapEx choices on Map 1 (round 1, first start)."),
    nbf.v4.new_code_cell('''from mapexrl.planners import MapExPlanner
m1 = smaps[0][0]
pred = make_predictor(predictor, m1)
demo = us.StudySession(m1, pred, starts["rounds_1_2"][m1.map_id][0], participant="demo",
                       map_label=labels[m1.map_id], predictor_name=pred_label)
planner = MapExPlanner()
planner.reset(0)
for _ in range(3):
    if demo.done:
        break
    k = planner.choose(demo.decision)
    demo.choose(int(np.flatnonzero(demo.candidates == k)[0]))
p = fig_dir / f"user_study_interface{sfx}.png"
us.draw_study_view(demo, p)
display(Image(filename=str(p)))'''),
    nbf.v4.new_markdown_cell("## Play\n\nSet `interactive = True` (or run this cell in JupyterLab). Change `round_` and the start to play rounds 2 and 3."),
    nbf.v4.new_code_cell('''if interactive:
    round_ = 1
    m, label = smaps[0]
    start = starts[us.ROUND_SET[round_]][m.map_id][0]
    app = us.StudyApp(us.StudySession(m, make_predictor(predictor, m), start, round_=round_,
                                      participant=participant, map_label=label,
                                      predictor_name=pred_label), sessions_dir)
    display(app.widget)'''),
]
nb = nbf.v4.new_notebook()
nb.cells = cells
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nb.metadata["language_info"] = {"name": "python"}
nbf.write(nb, "notebooks/05_user_study.ipynb")
