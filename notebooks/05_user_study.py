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
# # 05 · The user study: protocol, Table I, Fig. 4 and the playable interface
#
# The paper's user study (section III; SPEC §10) on Maps 1, 2 and 4: one set of starts for rounds 1 & 2 and another for round 3 (`mapexrl/data/user_study_starts_v1.json`, 5 starts per set and map: the paper changed the starts every three of its 13 participants). MapEx and MapExRL play every start once (both are deterministic), scored with the study reward IoU × 1000 + B_r. The human rows of Table I are the paper's, **quoted, not rerun**; sessions played with the interface below are saved under `results/user_study/sessions/` (ignored by git) and appear as new human rows the next time this notebook runs.
#
# **To play:** open this notebook in JupyterLab, set `interactive = True` and run all cells. The interface appears at the end; click an orange frontier on the map of what the robot has seen, the robot drives there and both maps update. The episode ends at 95 % IoU, when the budget is spent or when no frontier is left, and is saved. Playing writes no committed file: the study episodes and Table I are read, not rewritten, and the figures go to a temporary folder. How to play and what is recorded: `docs/user_study.md`.

# %% tags=["parameters"]
# Parameters (papermill)
profile = "paper"  # quick or paper
seed = 0  # unused: the study starts are fixed (mapexrl/data/user_study_starts_v1.json)
data_dir = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
fig_dir = None  # folder for figures (None: the run's, mapexrl.pipeline.stage_paths: figures/ on the KTH maps; a temporary one when playing)
results_dir = None  # folder for tables (None: the run's: results/ on the KTH maps)
sessions_dir = None  # saved human sessions (None: results/user_study/sessions, ignored by git)
methods = "mapex,mapexrl"
starts_per_set = None  # None: 5 (paper) or 1 (quick)
jobs = -1  # worker processes (-1: all cores)
reevaluate = False  # delete the finished study episodes and run them again
interactive = False  # play: show the study interface at the end and write no committed file
participant = "anonymous"  # recorded with a played session
play_map = "Map 1"  # the study map to play: Map 1, Map 2 or Map 4
play_round = 1  # 1 or 2 (the same starts) or 3 (other starts)
play_start = 0  # which start of the round's set (0 .. starts_per_set - 1)
from_scratch = False  # as reevaluate

# %%
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from mapexrl import evaluation, tables, user_study as us, viz
from mapexrl.pipeline import profile_setup
from mapexrl.registry import make_predictor
from mapexrl.sources import maps_for

setup = profile_setup(profile, methods, data_dir)  # where this run writes (other maps than KTH: under work/generated/)
quick, sfx, predictor, policy_dir, paths = setup.quick, setup.sfx, setup.predictor, setup.policy_dir, setup.paths
methods, pred_label = list(setup.methods), setup.pred_label
# playing writes no committed file: figures go to a temporary folder, tables are not rewritten
fig_dir = Path(fig_dir or (tempfile.mkdtemp(prefix="mapexrl_05_") if interactive else paths.figures))
results_dir = Path(results_dir or paths.results)
out_dir = results_dir / f"user_study{sfx}"
sessions_dir = Path(sessions_dir or us.SESSIONS_DIR)
n = starts_per_set or (1 if quick else us.GROUPS)
test = maps_for("test", data_dir)
smaps = us.study_maps(test.maps)
labels = {m.map_id: label for m, label in smaps}
table1 = us.table1_filter(smaps, predictor=pred_label, groups=n)  # which sessions Table I counts
starts = table1.starts
display(Markdown(f"**Maps:** {'KTH floor plans' if test.kth else '**GENERATED floor plans (no KTH data found): not comparable to the paper**'}; "
                 f"study maps {', '.join(f'{l} ({i})' for i, l in labels.items())}; {n} starts per set"))
pd.DataFrame([{"set": s, "map": labels[k], "starts (row, col)": [tuple(map(int, c)) for c in v]}
              for s, d in starts.items() for k, v in d.items()])

# %% [markdown]
# ## MapEx and MapExRL from the study starts
#
# When playing (`interactive = True`) the finished study episodes are read, not run or rewritten.

# %%
folders = {name: out_dir / f"episodes_{name}" for name in us.SET_LABEL}
if interactive and (out_dir / "policy_rows.csv").exists():
    policy_rows = pd.read_csv(out_dir / "policy_rows.csv")
    wall = None
    print(f"{len(policy_rows)} study episodes read from {out_dir / 'policy_rows.csv'}")
else:
    if (reevaluate or from_scratch) and out_dir.exists():
        for name in us.SET_LABEL:
            shutil.rmtree(folders[name], ignore_errors=True)
    t = time.perf_counter()
    parts = []
    for name, eps in us.study_episodes(methods, starts).items():
        spec = evaluation.RunSpec(out_dir=str(folders[name]), predictor=predictor, data_dir=data_dir,
                                  code_version=evaluation.code_version(), kth=test.kth, policy_dir=policy_dir)
        rows = evaluation.evaluate(eps, spec, n_jobs=jobs, replace=True)  # never reuse another run's episodes
        keys = {e.key for e in eps}
        rows = rows[[evaluation.row_key(r) in keys for r in rows.itertuples()]]
        parts.append(us.table1_rows(rows, name, labels))
    wall = time.perf_counter() - t
    policy_rows = pd.concat(parts, ignore_index=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    policy_rows.to_csv(out_dir / "policy_rows.csv", index=False)
    print(f"{len(policy_rows)} study episodes in {wall:.1f} s")
policy_rows.groupby(["row", "map"])["reward_user_study"].mean().unstack().round(0)

# %% [markdown]
# ## Table I

# %%
humans = us.load_sessions(sessions_dir, table1=table1, report=True)
rows1 = pd.concat([policy_rows[["row", "map", "reward_user_study"]], humans[["row", "map", "reward_user_study"]]],
                  ignore_index=True)
summary1 = tables.summarise_table1(rows1)
md = tables.markdown_table1(summary1)
head = (f"**Table I**: {len(policy_rows)} policy episodes ({n} starts per set and map), predictor '{pred_label}', "
        f"{'KTH maps' if test.kth else 'GENERATED maps (no KTH data)'}; {len(humans)} human session(s) recorded with our interface.\n\n")
if not interactive:
    summary1.to_csv(out_dir / "table1.csv", index=False)
    (out_dir / "table1.md").write_text(head + md)
    (out_dir / "command.txt").write_text(
        f"notebooks/05_user_study.ipynb via papermill (./reproduce.sh, profile {profile}); executed copy in "
        f"{paths.rel(paths.executed('05_user_study'))}\nstarts: mapexrl/data/user_study_starts_v{us.STARTS_VERSION}.json ({n} per set)\n"
        f"predictor {pred_label}, policies {policy_dir or 'weights/policies'}\nhuman sessions: "
        f"{paths.rel(sessions_dir)}\n"
        f"wall time of the study episodes: {wall:.1f} s\ncode version: {evaluation.code_version()}\n")
display(Markdown(head + md))

# %% [markdown]
# ## Trajectories on Map 4 (paper Fig. 4)
#
# The paper shows three participants and MapEx from one round-1 start; we draw MapEx, MapExRL and any human sessions saved for that start.

# %%
m4 = [m for m, l in smaps if l == "Map 4"][0]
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
display(Image(filename=str(p)))

# %% [markdown]
# ## Play (paper Fig. 2)
#
# With `interactive = True` the study interface appears below: the status bar (budget, IoU, the reward and its formula), the predicted map and the map of what the robot has seen; click a numbered orange frontier to drive there (the number buttons below the maps do the same). `play_map`, `play_round` and `play_start` choose the episode. The screenshot is the interface in headless Chromium, taken by `tests/test_study_browser.py`:
#
# ![the study interface](../figures/user_study_interface.png)

# %%
if interactive:
    m, label = next((m, l) for m, l in smaps if l == play_map)
    start = starts[us.ROUND_SET[play_round]][m.map_id][play_start]
    session = us.StudySession(m, make_predictor(predictor, m), start, round_=play_round,
                              participant=participant, map_label=label)
    app = us.StudyApp(session, sessions_dir, table1=table1)  # runs the network once first: a few seconds
    display(app.widget)
