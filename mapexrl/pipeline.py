"""The main job: run the notebooks in order with papermill (``./reproduce.sh`` calls this).

A stage whose outputs exist and whose inputs (the notebook, its parameters, the library source
and the files it names) are unchanged since its last successful run is skipped. Executed notebooks
go to ``results/notebooks/``, stage times and disk to ``results/notebooks/timings.json``.

  --from-scratch   rerun everything, retraining every model
  --reevaluate     rerun the evaluation stages from no finished episode (no retraining)
  --no-train       never train: skip a training stage whose weights are absent
  --only STAGE     run only the stages whose names start with STAGE (repeatable)
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .config import REPO_ROOT, resolve_data_dir
from .maps import available_maps, split_ids
from .registry import missing_policy


@dataclass(frozen=True)
class Stage:
    name: str
    notebook: str
    """Path relative to the repository root."""
    outputs: tuple[str, ...]
    """Files (relative to the root) the stage must leave behind; ``{suffix}`` is ``_quick``
    under the quick profile and empty otherwise, ``{weights}`` the profile's weights root."""
    inputs: tuple[str, ...] = field(default_factory=tuple)
    """Extra files or folders whose content the stage depends on (the library is implied)."""
    params: tuple[tuple[str, object], ...] = ()
    """Extra papermill parameters of this stage (e.g. the SAC variant)."""
    evaluates: bool = False
    """The notebook runs episodes and takes ``reevaluate`` (``--reevaluate``)."""
    trains: bool = False
    """The notebook trains weights (its first output); ``--no-train`` skips it when they are absent."""
    data_param: str = "data"
    """The notebook's parameter naming the data folder (the CLI's ``--data``)."""


#: the committed weights the evaluation stages depend on (a retrained policy reruns them)
TRAINED_WEIGHTS = ("{weights}/predictor", "{weights}/policies/mapexrl/policy.pt",
                   "{weights}/policies/no_pred/policy.pt",
                   "{weights}/policies/motion_primitive/policy.pt")
#: where stages write; the disk each stage takes is the growth of these folders
OUTPUT_ROOTS = ("weights", "results", "figures", "work")

STAGES: tuple[Stage, ...] = (
    Stage("00_maps", "notebooks/00_maps.ipynb",
          outputs=("figures/test_maps{suffix}.png", "figures/all_maps{suffix}.png",
                   "figures/generated_gallery{suffix}.png", "results/maps{suffix}.csv")),
    Stage("01_train_predictor", "notebooks/01_train_predictor.ipynb",
          outputs=("{weights}/predictor/manifest.json", "figures/predictor_quality{suffix}.png",
                   "figures/predictor_loss{suffix}.png", "figures/predictor_gallery{suffix}.png",
                   "results/predictor/quality{suffix}.csv"), trains=True),
    Stage("02_train_mapexrl", "notebooks/02_train_mapexrl.ipynb",
          outputs=("{weights}/policies/mapexrl/policy.pt", "figures/training_mapexrl{suffix}.png"),
          params=(("variant", "mapexrl"),), trains=True),
    Stage("02_train_no_pred", "notebooks/02_train_mapexrl.ipynb",
          outputs=("{weights}/policies/no_pred/policy.pt", "figures/training_no_pred{suffix}.png"),
          params=(("variant", "no_pred"),), trains=True),
    Stage("03_train_motion_primitive", "notebooks/03_train_motion_primitive.ipynb",
          outputs=("{weights}/policies/motion_primitive/policy.pt",
                   "figures/training_motion_primitive{suffix}.png"), trains=True),
    Stage("04_evaluate", "notebooks/04_evaluate.ipynb",
          outputs=("results/table2{suffix}/table2.md", "results/table2{suffix}/table2.csv",
                   "results/table2{suffix}/table2.tex", "results/table2{suffix}/ranking.csv",
                   "results/table2{suffix}/improvements.csv",
                   "results/table2{suffix}/iou_vs_distance.csv",
                   "figures/iou_vs_distance{suffix}.png", "figures/trajectories_map2{suffix}.png"),
          inputs=("mapexrl/data", *TRAINED_WEIGHTS), evaluates=True),
    Stage("05_user_study", "notebooks/05_user_study.ipynb",
          outputs=("results/user_study{suffix}/table1.md", "results/user_study{suffix}/table1.csv",
                   "results/user_study{suffix}/policy_rows.csv",
                   "figures/user_study_map4{suffix}.png"),
          inputs=("mapexrl/data", "results/user_study/sessions", *TRAINED_WEIGHTS),
          evaluates=True, data_param="data_dir"),
    Stage("06_diagnostics", "notebooks/06_diagnostics.ipynb",
          outputs=("results/diagnostics{suffix}/paired.md",
                   "results/diagnostics{suffix}/observation_and_training_stats.json",
                   "results/diagnostics{suffix}/predictor_train_vs_test.md",
                   "results/predictor{suffix}/auroc_error_profile.md",
                   "results/predictor{suffix}/auroc_scores.md",
                   "results/predictor{suffix}/auroc_variants.md",
                   "figures/diagnostics_mapexrl_vs_mapex{suffix}.png"),
          inputs=("mapexrl/data", "results/table2{suffix}/table2.csv", *TRAINED_WEIGHTS),
          evaluates=True),
)


def _profile_paths(paths, profile: str) -> list[str]:
    suffix = "_quick" if profile == "quick" else ""
    weights = "work/quick" if profile == "quick" else "weights"
    return [p.format(suffix=suffix, weights=weights) for p in paths]


@dataclass(frozen=True)
class ProfileSetup:
    """What the evaluation notebooks derive from their profile (see :func:`profile_setup`)."""

    quick: bool
    sfx: str
    """``"_quick"`` for the quick profile, else empty: the suffix of its output files."""
    weights: Path
    predictor: str
    """Predictor spec of the profile's ensemble (``"ensemble"`` or ``"ensemble:DIR"``)."""
    policy_dir: str | None
    """Folder of the profile's trained policies (None: the committed weights)."""
    methods: tuple[str, ...]
    """The requested methods whose policy exists (untrained ones are left out, with a warning)."""
    untrained: dict
    """Left-out method -> the missing policy file."""

    @property
    def pred_label(self) -> str:
        return self.predictor.replace(str(REPO_ROOT) + "/", "")


def profile_setup(profile: str, methods: str = "") -> ProfileSetup:
    """Weights, predictor and policies of a profile, and which of ``methods`` (comma-separated)
    can run; prints a warning naming each method left out for want of a trained policy."""
    quick = profile == "quick"
    weights = REPO_ROOT / _profile_paths(["{weights}"], profile)[0]
    predictor = f"ensemble:{weights / 'predictor'}" if quick else "ensemble"
    policy_dir = str(weights / "policies") if quick else None
    wanted = [m.strip() for m in methods.split(",") if m.strip()]
    untrained = {m: p for m in wanted if (p := missing_policy(m, policy_dir)) is not None}
    for m, path in untrained.items():
        print(f"WARNING: {m} is left out: no trained policy at {path} (train it with notebook 02/03)")
    return ProfileSetup(quick, "_quick" if quick else "", weights, predictor, policy_dir,
                        tuple(m for m in wanted if m not in untrained), untrained)


def stage_outputs(stage: Stage, profile: str) -> list[str]:
    return _profile_paths(stage.outputs, profile)


def _hash_paths(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for f in files:
            if f.suffix in (".pyc",) or "__pycache__" in f.parts:
                continue
            h.update(str(f.relative_to(REPO_ROOT) if f.is_relative_to(REPO_ROOT) else f).encode())
            h.update(f.read_bytes() if f.exists() else b"<missing>")
    return h.hexdigest()


def stage_stamp(stage: Stage, params: dict) -> str:
    inputs = _profile_paths(stage.inputs, params.get("profile", "paper"))
    paths = [REPO_ROOT / stage.notebook, REPO_ROOT / "mapexrl"] + \
        [REPO_ROOT / p for p in inputs if (REPO_ROOT / p).exists()]
    params = {**params, **dict(stage.params)}
    return hashlib.sha256((_hash_paths(paths) + json.dumps(params, sort_keys=True)).encode()).hexdigest()


def _tree_bytes(roots=OUTPUT_ROOTS) -> int:
    total = 0
    for r in roots:
        for dirpath, _, files in os.walk(REPO_ROOT / r):
            for f in files:
                try:
                    total += os.path.getsize(os.path.join(dirpath, f))
                except OSError:
                    pass
    return total


def _record_timings(path: Path, timings: list[dict]) -> None:
    """Merge this run's stage records into ``path`` (stages not run keep their last record)."""
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update({t["stage"]: t for t in timings if t["status"] != "skipped"})
    path.write_text(json.dumps(old, indent=1))


def data_banner(data_dir: str | None) -> bool:
    """Print where the maps come from; True when the KTH test maps are present."""
    root = resolve_data_dir(data_dir)
    have = set(available_maps(root))
    kth = set(split_ids("all")) <= have
    if kth:
        print(f"[data] KTH floor plans from {root}")
    else:
        bar = "!" * 78
        print(f"{bar}\n!! No KTH maps in {root}.\n!! The pipeline runs on GENERATED floor plans: "
              f"its tables are not comparable to the paper.\n!! Point MAPEXRL_DATA at the "
              f"kth_test_maps/ folder of a MapEx clone for the real data.\n{bar}")
    return kth


def run(profile: str = "paper", from_scratch: bool = False, data_dir: str | None = None,
        stages: tuple[Stage, ...] = STAGES, out_dir: Path | None = None,
        reevaluate: bool = False, only: tuple[str, ...] = (), no_train: bool = False) -> int:
    """Run the stages in order (``only``: just the stages whose names start with one of these).

    ``reevaluate`` reruns the stages that run episodes, deleting their finished episodes first,
    but retrains nothing: with the committed weights this regenerates every table and figure.
    ``no_train`` skips a training stage whose weights are absent (the evaluation stages then
    leave that method out and say so) instead of training it.
    """
    import papermill as pm

    out_dir = Path(out_dir or REPO_ROOT / "results" / "notebooks")
    out_dir.mkdir(parents=True, exist_ok=True)
    kth = data_banner(data_dir)
    params = {"profile": profile, "data_dir": data_dir, "kth": kth}
    total = time.perf_counter()
    timings = []
    if only:
        stages = tuple(st for st in stages if st.name.startswith(tuple(only)))
        if not stages:
            print(f"no stage matches {', '.join(only)}", file=sys.stderr)
            return 2
    for stage in stages:
        suffix = "_quick" if profile == "quick" else ""
        stamp_file = out_dir / f"{stage.name}{suffix}.stamp"
        stamp = stage_stamp(stage, params)
        outputs = stage_outputs(stage, profile)
        done = all((REPO_ROOT / o).exists() for o in outputs)
        if no_train and stage.trains and not (REPO_ROOT / outputs[0]).exists():
            print(f"[{stage.name}] skipped (--no-train): no weights at {outputs[0]}")
            timings.append({"stage": stage.name, "status": "skipped"})
            continue
        forced = reevaluate and stage.evaluates
        # --no-train never retrains, even with --from-scratch
        scratch = from_scratch and not (no_train and stage.trains)
        if not from_scratch and not forced and done and stamp_file.exists() \
                and stamp_file.read_text() == stamp:
            print(f"[{stage.name}] up to date, skipped")
            timings.append({"stage": stage.name, "status": "skipped"})
            continue
        disk0 = _tree_bytes()
        print(f"[{stage.name}] running {stage.notebook} (profile {profile})", flush=True)
        t = time.perf_counter()
        executed = out_dir / f"{stage.name}{suffix}.ipynb"
        try:
            pm.execute_notebook(str(REPO_ROOT / stage.notebook), str(executed),
                                parameters={"profile": profile, stage.data_param: data_dir,
                                            **dict(stage.params),
                                            **({"from_scratch": True} if scratch else {}),
                                            **({"reevaluate": True} if forced else {})},
                                cwd=str(REPO_ROOT / "notebooks"), progress_bar=False,
                                kernel_name="python3")
        except Exception as exc:  # papermill wraps the cell's error; say where to look
            print(f"\n[{stage.name}] FAILED after {time.perf_counter() - t:.1f} s: "
                  f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}\n"
                  f"  the executed notebook with the failing cell is {executed}", file=sys.stderr)
            return 1
        missing = [o for o in outputs if not (REPO_ROOT / o).exists()]
        if missing:
            print(f"[{stage.name}] FAILED: finished without writing {', '.join(missing)}",
                  file=sys.stderr)
            return 1
        stamp_file.write_text(stamp)
        dt = time.perf_counter() - t
        timings.append({"stage": stage.name, "status": "ran", "seconds": round(dt, 1),
                        "disk_mb": round((_tree_bytes() - disk0) / 2 ** 20, 1),
                        "profile": profile, "from_scratch": scratch,
                        "reevaluate": bool(forced), "finished": time.strftime("%Y-%m-%d %H:%M:%S")})
        print(f"[{stage.name}] done in {dt:.1f} s")
        _record_timings(out_dir / f"timings{suffix}.json", timings)
    print("\nstage timings: " + ", ".join(
        f"{t['stage']} {'skipped' if t['status'] == 'skipped' else str(t['seconds']) + ' s'}"
        for t in timings) + f"; total {time.perf_counter() - total:.1f} s")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.pipeline", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", choices=("quick", "paper"), default="paper")
    ap.add_argument("--from-scratch", action="store_true", help="rerun every stage")
    ap.add_argument("--reevaluate", action="store_true",
                    help="rerun the evaluation stages from no finished episode (no retraining)")
    ap.add_argument("--no-train", action="store_true",
                    help="never train: skip a training stage whose weights are absent")
    ap.add_argument("--only", action="append", default=[], metavar="STAGE",
                    help="run only the stages whose names start with this (repeatable)")
    ap.add_argument("--data", default=None, help="folder of maps in MapEx format")
    args = ap.parse_args(argv)
    return run(args.profile, args.from_scratch, args.data, reevaluate=args.reevaluate,
               only=tuple(args.only), no_train=args.no_train)


if __name__ == "__main__":
    raise SystemExit(main())
