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
# # 06 · Diagnostics: why our MapExRL does not beat MapEx, and where the predictor is wrong
#
# Measurements behind `results/diagnostics/README.md` and the AUROC reports of `results/predictor/` (`mapexrl.diagnostics`). Not tables of the paper. The test maps are used only to measure; nothing is tuned on them.
#
# * the paired reward differences against MapEx on the training and test maps (`paired.md`, the figure), from the Table II episodes and the training-map episodes of `results/diagnostics/`;
# * what the trained MapExRL policy sees (observation statistics) and its SAC training scalars;
# * the ensemble's errors and its uncertainty (`auroc_error_profile.md`, `auroc_scores.md`, `auroc_variants.md`), and on its training maps against the test maps (`predictor_train_vs_test`);
# * with `train_variants=True`, the differently trained ensembles of `auroc_train_variants.md` (about 1 h on 2 cores; they are not committed, so by default the committed report stays).
#
# Inputs it does not rerun: the training-map episodes (`train_maps`, `train_maps_no_pred`, `slot_rules_train`) and the checkpoint episodes (`train_maps_ckpt*`, `test_maps_ckpt8000`; the checkpoints are not committed), each made by the command in its folder's `command.txt`; the training-map rows of MapEx, MapExRL, Random and the rules (`train_maps`) are run through the evaluation runner, which reuses finished episodes of the same run and runs again those of another (weights, config, library); `rerun_training_maps=True` deletes them first (about 5 min on 2 idle cores).

# %% tags=["parameters"]
# Parameters (papermill)
profile = "paper"  # quick: outputs get a _quick suffix, one start per map
data = None  # folder of maps in MapEx format (None: MAPEXRL_DATA, else the shared KTH folder)
starts = None  # starts per training map (None: 3, or 1 for the quick profile)
jobs = -1  # worker processes (-1: all cores)
train_variants = False  # train the AUROC variant ensembles that are missing (about 12 min each)
variants_dir = None  # where they are kept (None: work/auroc)
fig_dir = None  # folder for figures (None: the run's, mapexrl.pipeline.stage_paths: figures/ on the KTH maps)
results_dir = None  # folder for tables (None: the run's: results/ on the KTH maps)
rerun_training_maps = False  # delete the training-map rows first and run them all again
from_scratch = False  # as rerun_training_maps, from no finished episode

# %%
import json
import shutil
import time
from pathlib import Path

import torch
from IPython.display import Image, Markdown, display

from mapexrl import evaluation, registry, tables
from mapexrl.artifacts import policy_path
from mapexrl.config import REPO_ROOT, configure
from mapexrl.diagnostics import pairs, policies, predictor
from mapexrl.pipeline import profile_setup
from mapexrl.prediction import quality
from mapexrl.rl.checkpoints import load_policy
from mapexrl.sources import maps_for
from mapexrl.starts import load_eval_starts
from mapexrl.tables import df_to_markdown

torch.set_num_threads(2)
setup = profile_setup(profile, "", data)  # where this run writes (other maps than KTH: under work/generated/)
paths, quick, sfx = setup.paths, setup.quick, setup.sfx
fig_dir = Path(fig_dir or paths.figures)
results_dir = Path(results_dir or paths.results)
diag, pred_dir = results_dir / f"diagnostics{sfx}", results_dir / f"predictor{sfx}"
diag.mkdir(parents=True, exist_ok=True)
pred_dir.mkdir(parents=True, exist_ok=True)
variants_dir = Path(variants_dir or REPO_ROOT / "work" / "auroc")
test, train = maps_for("test", data), maps_for("train", data)
test_maps, train_maps = (test.maps[:2], train.maps[:3]) if quick else (test.maps, train.maps)
eval_dir = paths.episodes  # Table II's episodes (notebook 04)
predictor_name = setup.predictor
ensemble = registry.ensemble(predictor_name.partition(":")[2] or None)
note = tables.write_report


# %% [markdown]
# ## Rules on the training maps, paired differences

# %%
train_dir = diag / "train_maps"
if (from_scratch or rerun_training_maps) and train_dir.exists():
    shutil.rmtree(train_dir)
# finished episodes of the same run are reused, those of another run (weights, config, library) run again
cfg = configure(starts=starts or (1 if quick else 3), budget=paths.budget, data=data)  # quick: a shorter budget
methods = ["mapex", "mapexrl", "random", "utility_greedy", "prediction_greedy", "random_utility_top_n"]
train_rows, wall = evaluation.run_protocol(methods, train_maps, train_dir, predictor_name, cfg, kth=train.kth,
                                           policy_dir=setup.policy_dir, n_jobs=jobs, replace=True)
evaluation.log_invocation(train_dir / "command.txt", f"notebooks/06_diagnostics.ipynb (stage 06): evaluation.run_protocol({methods}, "
                          f"training maps, {cfg.evaluation.starts} starts, predictor {predictor_name})",
                          train_rows.attrs["n_run"], len(train_rows), wall)
ckpts = {diag / f"{where}_ckpt{c}": f"ckpt{c}" for where, c in (("train_maps", 5500), ("train_maps", 8000), ("test_maps", 8000))}
train_sources = [train_dir, diag / "train_maps_no_pred", *list(ckpts)[:2]]
if "utility_greedy" not in set(pairs.load_episodes([train_dir]).get("method", [])):
    train_sources.append(diag / "slot_rules_train")  # the rules' rows from before they were library methods
sources = {"training maps": pairs.load_episodes(train_sources, ckpts),
           "test maps": pairs.load_episodes([eval_dir, list(ckpts)[2]], ckpts)}
table = pairs.paired_table(sources)
(diag / "paired.md").write_text(
    "# Paired reward differences (same map and start), mean and 95 % t interval\n\n"
    "Produced by notebooks/06_diagnostics.ipynb (stage 06). `prediction_greedy`, `utility_greedy`, "
    "`random_utility_top_n` are the rule planners of `mapexrl.planners`.\n\n" + df_to_markdown(table, digits=1, index=False) + "\n")
display(Image(filename=str(pairs.paired_figure(sources, fig_dir / f"diagnostics_mapexrl_vs_mapex{sfx}.png"))))
table.round(1)

# %% [markdown]
# ## What the trained MapExRL policy sees, and its training scalars

# %%
policy_dir = paths.policies
stats = policies.observation_stats(load_policy(policy_path("mapexrl", policy_dir), "sac"), train_maps, predictor_name,
                                   decisions=30 if quick else 300)
stats.update(policies.training_scalars(policy_dir / "mapexrl"))
(diag / "observation_and_training_stats.json").write_text(json.dumps(stats, indent=1))
{k: v for k, v in stats.items() if k != "frontier_vector"}

# %% [markdown]
# ## Where the ensemble is wrong, and what its uncertainty says

# %%
t = time.perf_counter()
snaps = quality.test_snapshots(test_maps, load_eval_starts(test_maps), n_starts=1 if quick else 3)
snap_s = time.perf_counter() - t
t = time.perf_counter()
profile_table = predictor.error_profile(test_maps, snaps, ensemble)
note(pred_dir / "auroc_error_profile.md", "notebooks/06_diagnostics.ipynb, `mapexrl.diagnostics.predictor.error_profile`",
     time.perf_counter() - t + snap_s, f"Unknown cells of the building, {len(snaps)} test snapshots, means over "
     "snapshots.\n\n" + df_to_markdown(profile_table, digits=3) + "\n")
t = time.perf_counter()
scores = predictor.score_aurocs(test_maps, snaps, ensemble)
note(pred_dir / "auroc_scores.md", "notebooks/06_diagnostics.ipynb, `mapexrl.diagnostics.predictor.score_aurocs`",
     time.perf_counter() - t, f"AUROC for the unknown building cells where the ensemble's binarised mean is wrong, by "
     f"coverage level, means over {len(snaps)} test snapshots; the scores are defined in the function's docstring; "
     "`best f(...)` are fitted in-sample (optimistic ceilings).\n\n" + df_to_markdown(scores) + "\n")
t = time.perf_counter()
variants, means = predictor.uncertainty_variants(test_maps, snaps)
note(pred_dir / "auroc_variants.md", "notebooks/06_diagnostics.ipynb, `mapexrl.diagnostics.predictor.uncertainty_variants`",
     time.perf_counter() - t, f"AUROC of each uncertainty for the cells where the binarised mean is wrong, {len(snaps)} "
     "test snapshots; `(50 cm)`: errors the metric forgives are not counted.\n\n" + df_to_markdown(variants)
     + "\n\nMeans over snapshots:\n\n" + df_to_markdown(means) + "\n")
display(Markdown(df_to_markdown(profile_table, digits=3)))

# %% [markdown]
# ## Differently trained ensembles (only with `train_variants=True` or when they are kept)

# %%
folders = {v: variants_dir / f"ens_{v}_500" for v in predictor.TRAIN_VARIANTS}
if train_variants:
    for v, d in folders.items():
        predictor.train_variant(v, d)
if all((d / "manifest.json").exists() for d in folders.values()):
    t = time.perf_counter()
    q, by_level, vmeans = predictor.train_variant_quality(test_maps, snaps, {f"{v} (500 steps)": d for v, d in folders.items()}, ensemble)
    q.to_csv(pred_dir / "auroc_train_variants.csv", index=False)
    times = {v: json.loads((d / "manifest.json").read_text()) for v, d in folders.items()}
    note(pred_dir / "auroc_train_variants.md", "notebooks/06_diagnostics.ipynb with train_variants=True",
         time.perf_counter() - t, f"Variance AUROC and mean-prediction IoU, {len(snaps)} test snapshots "
         "(`mapexrl.diagnostics.predictor.train_variant`).\n\n" + df_to_markdown(by_level) + "\n\nMeans over snapshots:\n\n"
         + df_to_markdown(vmeans) + "\n\nTraining time per ensemble (3 members): "
         + ", ".join(f"{k} {m['train_time_s']:.0f} s" for k, m in times.items()) + ".\n")
else:
    print(f"the variant ensembles are not in {variants_dir}: {pred_dir / 'auroc_train_variants.md'} is left as it was "
          "(rerun with train_variants=True, about 1 h)")

# %% [markdown]
# ## The ensemble on its training maps against the test maps

# %%
t = time.perf_counter()
q, gain = predictor.train_vs_test({"test": test_maps, "train": train_maps}, ensemble, n_starts=1 if quick else 3,
                                  snapshots={"test": snaps})
q.to_csv(diag / "predictor_train_vs_test.csv", index=False)
note(diag / "predictor_train_vs_test.md", "notebooks/06_diagnostics.ipynb, `mapexrl.diagnostics.predictor.train_vs_test`",
     time.perf_counter() - t, "IoU gain of the binarised ensemble mean over the observed map alone (the paper's IoU), "
     "mean over snapshots; AUROC of the variance for wrong cells.\n\n" + df_to_markdown(gain, digits=3, index=False) + "\n")
gain.round(3)
