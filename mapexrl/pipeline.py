"""The main job: run the notebooks in order with papermill (``./reproduce.sh`` calls this).

A stage whose outputs exist and whose inputs (the notebook, its parameters, the library source
and the files it names) are unchanged since its last successful run is skipped. Executed notebooks
go to ``results/notebooks/``, stage times and disk to ``results/notebooks/timings.json``.

Where a run writes depends on its profile and its maps, decided in one place, :func:`stage_paths`,
which the pipeline and every notebook use: on the KTH maps, the repository's ``figures/``,
``results/`` and ``weights/`` (the quick profile: ``*_quick`` files and ``work/quick/``); on any
other maps (generated floor plans when the KTH maps are absent), everything under the git-ignored
``work/generated/`` (``work/generated/quick/`` for the quick profile), never over the committed
KTH results.

  --from-scratch   rerun everything, retraining every model
  --reevaluate     rerun the evaluation stages from no finished episode (no retraining)
  --no-train       never train: skip a training stage whose weights are absent
  --only STAGE     run only the stages whose names start with STAGE (repeatable)
"""
from __future__ import annotations

import argparse
import ast
import functools
import hashlib
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from unittest import mock

from traitlets.config import Config as TraitletsConfig

from .artifacts import code_sha, module_closure, module_file
from .config import REPO_ROOT, resolve_data_dir
from .maps import available_maps, split_ids
from .progress import PROGRESS_ENV
from .registry import TRAINED, missing_policy


@dataclass(frozen=True)
class Stage:
    name: str
    notebook: str
    """Path relative to the repository root."""
    outputs: tuple[str, ...]
    """Files (relative to the root) the stage must leave behind; ``{suffix}`` is ``_quick``
    under the quick profile and empty otherwise, ``{figures}``, ``{results}`` and ``{weights}``
    the run's folders (:class:`StagePaths`)."""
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


#: the committed weights the evaluation stages depend on (a retrained policy reruns them): the
#: ensemble and the policy file of every trained method of the registry
TRAINED_WEIGHTS = ("{weights}/predictor",
                   *(f"{{weights}}/policies/{name}/policy.pt" for name in TRAINED))
#: episode budget B of the quick profile's evaluation stages (04, 06): a smoke run; the paper
#: profile keeps the paper's 500 (the user-study stage always uses the study's budget)
QUICK_BUDGET = 200
#: where stages write; the disk each stage takes is the growth of these folders
OUTPUT_ROOTS = ("weights", "results", "figures", "work")

STAGES: tuple[Stage, ...] = (
    Stage("00_maps", "notebooks/00_maps.ipynb",
          outputs=("{figures}/test_maps{suffix}.png", "{figures}/all_maps{suffix}.png",
                   "{figures}/generated_gallery{suffix}.png", "{results}/maps{suffix}.csv")),
    Stage("01_train_predictor", "notebooks/01_train_predictor.ipynb",
          outputs=("{weights}/predictor/manifest.json", "{figures}/predictor_quality{suffix}.png",
                   "{figures}/predictor_loss{suffix}.png", "{figures}/predictor_gallery{suffix}.png",
                   "{results}/predictor/quality{suffix}.csv"), trains=True),
    Stage("02_train_mapexrl", "notebooks/02_train_mapexrl.ipynb",
          outputs=("{weights}/policies/mapexrl/policy.pt", "{figures}/training_mapexrl{suffix}.png"),
          params=(("variant", "mapexrl"),), trains=True),
    Stage("02_train_no_pred", "notebooks/02_train_mapexrl.ipynb",
          outputs=("{weights}/policies/no_pred/policy.pt", "{figures}/training_no_pred{suffix}.png"),
          params=(("variant", "no_pred"),), trains=True),
    Stage("03_train_motion_primitive", "notebooks/03_train_motion_primitive.ipynb",
          outputs=("{weights}/policies/motion_primitive/policy.pt",
                   "{figures}/training_motion_primitive{suffix}.png"), trains=True),
    Stage("04_evaluate", "notebooks/04_evaluate.ipynb",
          outputs=("{results}/table2{suffix}/table2.md", "{results}/table2{suffix}/table2.csv",
                   "{results}/table2{suffix}/table2.tex", "{results}/table2{suffix}/ranking.csv",
                   "{results}/table2{suffix}/improvements.csv",
                   "{results}/table2{suffix}/iou_vs_distance.csv",
                   "{figures}/iou_vs_distance{suffix}.png", "{figures}/trajectories_map2{suffix}.png"),
          inputs=("mapexrl/data", *TRAINED_WEIGHTS), evaluates=True),
    Stage("05_user_study", "notebooks/05_user_study.ipynb",
          outputs=("{results}/user_study{suffix}/table1.md", "{results}/user_study{suffix}/table1.csv",
                   "{results}/user_study{suffix}/policy_rows.csv",
                   "{figures}/user_study_map4{suffix}.png"),
          inputs=("mapexrl/data", "results/user_study/sessions", *TRAINED_WEIGHTS),
          evaluates=True, data_param="data_dir"),
    Stage("06_diagnostics", "notebooks/06_diagnostics.ipynb",
          outputs=("{results}/diagnostics{suffix}/paired.md",
                   "{results}/diagnostics{suffix}/observation_and_training_stats.json",
                   "{results}/diagnostics{suffix}/predictor_train_vs_test.md",
                   "{results}/predictor{suffix}/auroc_error_profile.md",
                   "{results}/predictor{suffix}/auroc_scores.md",
                   "{results}/predictor{suffix}/auroc_variants.md",
                   "{figures}/diagnostics_mapexrl_vs_mapex{suffix}.png"),
          inputs=("mapexrl/data", "{results}/table2{suffix}/table2.csv", *TRAINED_WEIGHTS),
          evaluates=True),
)


def is_kth_data(data_dir: str | os.PathLike | None = None) -> bool:
    """Whether the data folder (``data_dir``, else ``$MAPEXRL_DATA``, else the shared folder) holds
    every KTH map of the fixed split; without them the pipeline runs on generated floor plans."""
    return set(split_ids("all")) <= set(available_maps(resolve_data_dir(data_dir)))


@dataclass(frozen=True)
class StagePaths:
    """Where a run of the pipeline writes, for its profile and its maps (:func:`stage_paths`)."""

    profile: str
    kth: bool
    """The run is on the KTH maps: it writes the repository's (committed) result folders."""
    suffix: str
    """``"_quick"`` for the quick profile, else empty: the suffix of its output files."""
    figures: Path
    results: Path
    weights: Path
    """Root of the run's weights: ``predictor/``, ``policies/<variant>/``."""
    notebooks: Path
    """The executed notebooks, the stage stamps and the timings file."""
    episodes: Path
    """The episodes folder of Table II (notebook 04; notebook 06 reads it)."""
    repo: Path
    """The repository root the paths were made from."""

    @property
    def quick(self) -> bool:
        return self.profile == "quick"

    @property
    def budget(self) -> int | None:
        """Episode budget of the run's evaluation stages: :data:`QUICK_BUDGET` under the quick
        profile, None (the paper's) otherwise."""
        return QUICK_BUDGET if self.quick else None

    @property
    def policies(self) -> Path:
        """Folder of the run's trained policies (``<variant>/policy.pt``)."""
        return self.weights / "policies"

    @property
    def committed_weights(self) -> bool:
        """The run reads and trains the committed weights (KTH maps, paper profile)."""
        return self.weights == self.repo / "weights"

    @property
    def predictor(self) -> str:
        """Predictor spec of the run's ensemble: ``"ensemble"`` (the committed weights) or
        ``"ensemble:DIR"``."""
        return "ensemble" if self.committed_weights else f"ensemble:{self.weights / 'predictor'}"

    @property
    def policy_dir(self) -> str | None:
        """``policy_dir`` of the run's policies (None: the committed ones)."""
        return None if self.committed_weights else str(self.policies)

    def own_predictor(self, name: str) -> str:
        """The predictor ``name``, with ``"ensemble"`` (the committed one) meaning the run's own."""
        return self.predictor if name == "ensemble" else name

    def stamp(self, stage: str) -> Path:
        return self.notebooks / f"{stage}{self.suffix}.stamp"

    def executed(self, stage: str) -> Path:
        return self.notebooks / f"{stage}{self.suffix}.ipynb"

    @property
    def timings(self) -> Path:
        return self.notebooks / f"timings{self.suffix}.json"

    def rel(self, path: str | os.PathLike) -> str:
        """``path`` relative to the repository when it is inside it."""
        path = Path(path)
        return str(path.relative_to(self.repo)) if path.is_relative_to(self.repo) else str(path)

    def format(self, template: str) -> str:
        """A stage path template (``{figures}``, ``{results}``, ``{weights}``, ``{suffix}``),
        relative to the repository."""
        return template.format(suffix=self.suffix, figures=self.rel(self.figures),
                               results=self.rel(self.results), weights=self.rel(self.weights))


def stage_paths(profile: str = "paper", data: str | os.PathLike | None = None,
                kth: bool | None = None) -> StagePaths:
    """Where a run with ``profile`` on the maps of ``data`` (the CLI's ``--data``) writes: the
    pipeline's stage outputs, stamps and executed notebooks, and every notebook's defaults.

    On the KTH maps: ``figures/``, ``results/`` and ``weights/`` of the repository, the executed
    notebooks in ``results/notebooks/``; the quick profile writes ``*_quick`` files there and its
    weights and episodes to ``work/quick/``. On any other maps (generated floor plans): the same
    layout under the git-ignored ``work/generated/`` (``work/generated/quick/`` for the quick
    profile, with ``*_quick`` files), so that such a run never writes over the committed KTH
    results. ``kth`` overrides the look at the data folder."""
    quick = profile == "quick"
    kth = is_kth_data(data) if kth is None else kth
    if kth:
        root = REPO_ROOT
        weights = REPO_ROOT / "work" / "quick" if quick else REPO_ROOT / "weights"
        notebooks = REPO_ROOT / "results" / "notebooks"
        episodes = weights / "evaluation" if quick else REPO_ROOT / "results" / "evaluation" / "ensemble"
    else:
        root = REPO_ROOT / "work" / "generated"
        root = root / "quick" if quick else root
        weights, notebooks = root / "weights", root / "notebooks"
        episodes = root / "results" / "evaluation" / "ensemble"
    return StagePaths(profile, kth, "_quick" if quick else "", root / "figures", root / "results",
                      weights, notebooks, episodes, REPO_ROOT)


@dataclass(frozen=True)
class ProfileSetup:
    """What the evaluation notebooks derive from their profile and maps (see :func:`profile_setup`)."""

    quick: bool
    sfx: str
    """``"_quick"`` for the quick profile, else empty: the suffix of its output files."""
    weights: Path
    predictor: str
    """Predictor spec of the run's ensemble (``"ensemble"`` or ``"ensemble:DIR"``)."""
    policy_dir: str | None
    """Folder of the run's trained policies (None: the committed weights)."""
    methods: tuple[str, ...]
    """The requested methods whose policy exists (untrained ones are left out, with a warning)."""
    untrained: dict
    """Left-out method -> the missing policy file."""
    paths: StagePaths
    """Where the run writes (:func:`stage_paths`)."""

    @property
    def pred_label(self) -> str:
        return self.predictor.replace(str(REPO_ROOT) + "/", "")


def profile_setup(profile: str, methods: str = "", data: str | os.PathLike | None = None) -> ProfileSetup:
    """Weights, predictor and policies of a run (``profile`` on the maps of ``data``), and which of
    ``methods`` (comma-separated) can run; prints a warning naming each method left out for want
    of a trained policy."""
    paths = stage_paths(profile, data)
    wanted = [m.strip() for m in methods.split(",") if m.strip()]
    untrained = {m: p for m in wanted if (p := missing_policy(m, paths.policy_dir)) is not None}
    for m, path in untrained.items():
        print(f"WARNING: {m} is left out: no trained policy at {path} (train it with notebook 02/03)")
    return ProfileSetup(paths.quick, paths.suffix, paths.weights, paths.predictor, paths.policy_dir,
                        tuple(m for m in wanted if m not in untrained), untrained, paths)


def _as_paths(paths: StagePaths | str, data=None) -> StagePaths:
    return stage_paths(paths, data) if isinstance(paths, str) else paths


def stage_outputs(stage: Stage, paths: StagePaths | str, data=None) -> list[str]:
    """The files ``stage`` must leave behind, relative to the repository; ``paths``: the run's
    :class:`StagePaths`, or its profile (and ``data``, its maps)."""
    paths = _as_paths(paths, data)
    return [paths.format(o) for o in stage.outputs]


def stage_inputs(stage: Stage, paths: StagePaths | str, data=None) -> list[str]:
    """The extra inputs of ``stage`` (:attr:`Stage.inputs`), relative to the repository."""
    paths = _as_paths(paths, data)
    return [paths.format(p) for p in stage.inputs]


def _hash_paths(paths: list[Path]) -> str:
    """Content hash of files and folders (Python files by :func:`mapexrl.artifacts.code_sha`, so
    that comments and docstrings do not count; others by their bytes)."""
    h = hashlib.sha256()
    for p in paths:
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for f in files:
            if f.suffix in (".pyc",) or "__pycache__" in f.parts:
                continue
            h.update(str(f.relative_to(REPO_ROOT) if f.is_relative_to(REPO_ROOT) else f).encode())
            h.update(code_sha(f).encode() if f.exists() else b"<missing>")
    return h.hexdigest()


def _notebook_source(stage: Stage) -> Path:
    """The stage's notebook as Python: its jupytext pair (``.py``), whose markdown cells are
    comments, so that only code counts."""
    nb = REPO_ROOT / stage.notebook
    return nb.with_suffix(".py") if nb.with_suffix(".py").exists() else nb


def imported_modules(source: Path) -> set[str]:
    """The ``mapexrl`` modules a file imports, and every ``mapexrl`` module those import in turn
    (at module level or in a function: :mod:`grimp`'s import graph of the package), with the
    packages that hold them (their ``__init__`` runs first)."""
    text = source.read_text()
    if source.suffix == ".ipynb":   # a notebook without its jupytext pair: its code cells
        cells = json.loads(text).get("cells", [])
        text = "\n".join("".join(c["source"]) for c in cells if c.get("cell_type") == "code")
        text = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith(("%", "!")))
    named = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            named |= {a.name for a in node.names if a.name.split(".")[0] == "mapexrl"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "mapexrl":
            named.add(node.module)
            named |= {f"{node.module}.{a.name}" for a in node.names}
    return module_closure(sorted(named))


def stage_reads(stage: Stage, paths: StagePaths) -> list[Path]:
    """What a stage's stamp hashes: its notebook, the library modules it imports (transitively),
    the library's data files and the stage's extra inputs that exist."""
    nb = _notebook_source(stage)
    modules = sorted(module_file(m) for m in imported_modules(nb))
    return [nb, *modules, REPO_ROOT / "mapexrl" / "data"] + \
        [REPO_ROOT / p for p in stage_inputs(stage, paths) if (REPO_ROOT / p).exists()]


def stage_stamp(stage: Stage, params: dict, paths: StagePaths | None = None) -> str:
    """The stage's stamp: a hash of what it reads (:func:`stage_reads`) and of its parameters.
    A stage whose stamp file holds this value and whose outputs exist is up to date."""
    paths = paths or stage_paths(params.get("profile", "paper"), params.get("data_dir"))
    params = {**params, **dict(stage.params)}
    return hashlib.sha256((_hash_paths(stage_reads(stage, paths))
                           + json.dumps(params, sort_keys=True)).encode()).hexdigest()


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
    old.update({t["stage"]: {k: v for k, v in t.items() if k != "why"}
                for t in timings if t["status"] != "skipped"})
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(old, indent=1))


def data_banner(data_dir: str | None) -> bool:
    """Print where the maps come from; True when the KTH test maps are present."""
    root = resolve_data_dir(data_dir)
    kth = is_kth_data(data_dir)
    if kth:
        print(f"[data] KTH floor plans from {root}")
    else:
        bar = "!" * 78
        print(f"{bar}\n!! No KTH maps in {root}.\n!! The pipeline runs on GENERATED floor plans: "
              f"its tables are not comparable to the paper.\n!! Everything it writes goes to "
              f"work/generated/, never over the committed KTH results.\n!! Point MAPEXRL_DATA at "
              f"the kth_test_maps/ folder of a MapEx clone for the real data.\n{bar}")
    return kth


#: what ipykernel logs at the start of every kernel that talks TCP without CurveZMQ keys
#: (``ipykernel/kernelapp.py``, ``IPKernelApp.init_sockets``); :func:`kernel_config` avoids it
TCP_WARNING = "Kernel is running over TCP without encryption"


def kernel_config(ipc_dir: str | os.PathLike) -> TraitletsConfig:
    """Configuration of the stages' kernels (papermill -> nbclient -> jupyter_client).

    On POSIX the kernel talks to papermill over local IPC sockets in ``ipc_dir`` instead of TCP on
    localhost, so that ipykernel does not log :data:`TCP_WARNING` at every stage (the message is
    the kernel process's log, not a Python warning: ``warnings.filterwarnings`` cannot silence it).
    Elsewhere (no IPC sockets) the default, TCP."""
    c = TraitletsConfig()
    if os.name == "posix":
        c.KernelManager.transport = "ipc"
        c.KernelManager.ip = str(Path(ipc_dir) / "kernel")
    return c


def run_summary(paths: StagePaths, timings: list[dict], seconds: float | None = None) -> str:
    """The closing lines of a run: where Table II, Table I, the figures, the weights and the
    executed notebooks of this run (its profile and maps) are, and which stages ran or were skipped."""
    sfx = paths.suffix

    def shown(p: Path) -> str:
        return paths.rel(p) + ("" if p.exists() else "  (not written yet)")

    def folder(p: Path, pattern: str = "") -> str:
        return paths.rel(p) + "/" + (f"  ({pattern})" if pattern else "")

    maps = "KTH maps" if paths.kth else "GENERATED floor plans, apart from the committed KTH results"
    ran = [f"{t['stage']} ({t['seconds']} s)" for t in timings if t["status"] == "ran"]
    skipped = [f"{t['stage']} ({t.get('why', 'skipped')})" for t in timings if t["status"] == "skipped"]
    lines = [f"Outputs of this run (profile {paths.profile}, {maps}):",
             f"  Table II            {shown(paths.results / f'table2{sfx}' / 'table2.md')}",
             f"  Table I             {shown(paths.results / f'user_study{sfx}' / 'table1.md')}",
             f"  figures             {folder(paths.figures, f'*{sfx}.png' if sfx else '')}",
             f"  weights             {folder(paths.weights)}",
             f"  executed notebooks  {folder(paths.notebooks, f'*{sfx}.ipynb' if sfx else '')}",
             f"  ran:      {', '.join(ran) or 'nothing'}",
             f"  skipped:  {', '.join(skipped) or 'nothing'}"]
    if seconds is not None:
        lines.append(f"  total {seconds:.1f} s")
    return "\n".join(lines)


def run(profile: str = "paper", from_scratch: bool = False, data_dir: str | None = None,
        stages: tuple[Stage, ...] = STAGES, out_dir: Path | None = None,
        reevaluate: bool = False, only: tuple[str, ...] = (), no_train: bool = False) -> int:
    """Run the stages in order (``only``: just the stages whose names start with one of these).

    ``reevaluate`` reruns the stages that run episodes, deleting their finished episodes first,
    but retrains nothing: with the committed weights this regenerates every table and figure.
    ``no_train`` skips a training stage whose weights are absent (the evaluation stages then
    leave that method out and say so) instead of training it. Where it writes:
    :func:`stage_paths` (``out_dir``: another folder for the executed notebooks, stamps, timings).
    """
    import papermill as pm

    kth = data_banner(data_dir)
    paths = stage_paths(profile, data_dir, kth=kth)
    if out_dir is not None:
        paths = replace(paths, notebooks=Path(out_dir))
    paths.notebooks.mkdir(parents=True, exist_ok=True)
    params = {"profile": profile, "data_dir": data_dir, "kth": kth}
    total = time.perf_counter()
    timings = []
    if only:
        stages = tuple(st for st in stages if st.name.startswith(tuple(only)))
        if not stages:
            print(f"no stage matches {', '.join(only)}", file=sys.stderr)
            return 2
    # the kernels draw plain-text progress bars (mapexrl.progress) and their stderr is copied to
    # the terminal, so that a long stage shows its progress
    # (the variable is restored, or removed, on the way out)
    with mock.patch.dict(os.environ, {PROGRESS_ENV: "text"}):
        return _run_stages(stages, paths, params, from_scratch, reevaluate, no_train, total, timings, pm)


def _run_stages(stages, paths: StagePaths, params: dict, from_scratch: bool, reevaluate: bool,
                no_train: bool, total: float, timings: list[dict], pm) -> int:
    profile, data_dir = params["profile"], params["data_dir"]
    with tempfile.TemporaryDirectory(prefix="mapexrl-kernel-") as ipc_dir:
        for stage in stages:
            stamp_file = paths.stamp(stage.name)
            stamp = stage_stamp(stage, params, paths)
            outputs = stage_outputs(stage, paths)
            done = all((REPO_ROOT / o).exists() for o in outputs)
            if no_train and stage.trains and not (REPO_ROOT / outputs[0]).exists():
                print(f"[{stage.name}] skipped (--no-train): no weights at {outputs[0]}")
                timings.append({"stage": stage.name, "status": "skipped", "why": "--no-train"})
                continue
            forced = reevaluate and stage.evaluates
            # --no-train never retrains, even with --from-scratch
            scratch = from_scratch and not (no_train and stage.trains)
            if not from_scratch and not forced and done and stamp_file.exists() \
                    and stamp_file.read_text() == stamp:
                print(f"[{stage.name}] up to date, skipped")
                timings.append({"stage": stage.name, "status": "skipped", "why": "up to date"})
                continue
            disk0 = _tree_bytes()
            print(f"[{stage.name}] running {stage.notebook} (profile {profile})", flush=True)
            t = time.perf_counter()
            executed = paths.executed(stage.name)
            try:
                pm.execute_notebook(str(REPO_ROOT / stage.notebook), str(executed),
                                    parameters={"profile": profile, stage.data_param: data_dir,
                                                **dict(stage.params),
                                                **({"from_scratch": True} if scratch else {}),
                                                **({"reevaluate": True} if forced else {})},
                                    cwd=str(REPO_ROOT / "notebooks"), progress_bar=False,
                                    stderr_file=sys.stderr,
                                    kernel_name="python3", config=kernel_config(ipc_dir))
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
            _record_timings(paths.timings, timings)
    print("\n" + run_summary(paths, timings, time.perf_counter() - total))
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
