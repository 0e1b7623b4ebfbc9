"""The evaluation runner: (method, map, start) episodes in parallel worker processes.

Each finished episode is written at once by its worker, atomically (temporary file, then
``os.replace``): ``<out>/episodes/<method>__<map>__<start>.npz`` (trajectory, IoU curve, goals)
and then ``.json`` (the tidy row); a row's JSON exists only when its episode is complete. A rerun
skips every episode whose row exists, so an interrupted run (Ctrl-C, a killed worker, a stopped
machine) loses no finished episode. ``<out>/episodes.csv`` collects the rows.

Parallelism goes through joblib: ``backend="loky"`` (default, local processes, ``n_jobs=-1`` =
all cores) or ``backend="ray"`` to run the same jobs on a Ray cluster (the optional extra,
``environment/requirements-ray.txt``; connect with ``ray.init(address=...)`` or set
``RAY_ADDRESS`` first, else joblib starts a local instance).
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from . import registry
from .artifacts import atomic_write, atomic_write_text, code_version, library_sha
from .config import REPO_ROOT, Config
from .maps import Map, load_map
from .planners import run_episode
from .simulator import Simulator
from .sources import generated_maps
from .starts import (STARTS_PER_MAP, STARTS_SEED, STARTS_VERSION, draw_eval_starts,
                     load_eval_starts, starts_file)
from .progress import tqdm

__all__ = ["Episode", "RunSpec", "code_version", "draw_eval_starts", "episodes_for", "evaluate",
           "episode_seed", "finished", "load_episode", "load_eval_starts", "load_rows", "row_key", "run_job", "run_protocol",
           "RunMismatch", "config_sha", "expected_identity", "log_invocation", "mismatches", "starts_file", "weights_tags", "STARTS_PER_MAP", "STARTS_SEED",
           "STARTS_VERSION"]


# --- episodes -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Episode:
    method: str
    map_id: str
    start_index: int
    start: tuple[int, int]
    seed: int

    @property
    def key(self) -> str:
        """File name stem: method (made file-safe), map, start index."""
        method = re.sub(r"[^A-Za-z0-9_-]+", "-", self.method)
        return f"{method}__{self.map_id}__{self.start_index:02d}"


def row_key(row) -> str:
    """The episode file stem of a result row (a namedtuple/Series with method, map, start_index)."""
    return Episode(row.method, row.map, int(row.start_index), (0, 0), 0).key


def episode_seed(seed: int, map_id: str, start_index: int) -> int:
    """The seed of the episode from start ``start_index`` of map ``map_id``: a function of the
    two (and of the run's ``seed``) only, so that evaluating a subset of the maps, or the maps in
    another order, gives every episode the same seed, and every method the same seed on the same
    episode."""
    return seed * 100_003 + (zlib.crc32(map_id.encode()) % 1_000_000) * 1000 + int(start_index)


def episodes_for(methods: Sequence[str], starts: dict[str, np.ndarray], seed: int = 0) -> list[Episode]:
    """Every (method, map, start) combination, seeded by :func:`episode_seed`."""
    return [Episode(method, map_id, i, (int(r), int(c)), episode_seed(seed, map_id, i))
            for map_id, cells in starts.items() for i, (r, c) in enumerate(np.asarray(cells))
            for method in methods]


@functools.lru_cache(maxsize=32)
def _map(map_id: str, data_dir: str | None) -> Map:
    if map_id.startswith("gen_"):
        for m in generated_maps("all"):
            if m.map_id == map_id:
                return m
    return load_map(map_id, data_dir)


@dataclass(frozen=True)
class RunSpec:
    """What every job of one evaluation shares (picklable)."""

    out_dir: str
    predictor: str = "observed"
    data_dir: str | None = None
    code_version: str = ""
    kth: bool = True
    torch_threads: int = 1
    """Threads per worker for a torch predictor/policy (workers x threads <= cores)."""
    policy_dir: str | None = None
    """Folder of trained policies (``<dir>/<variant>/policy.pt``); None: the committed weights."""
    library_sha: str = ""
    """:func:`mapexrl.artifacts.library_sha` of the code that runs the episodes."""


def weights_tags(method: str, spec: RunSpec, map_id: str | None = None) -> dict:
    """:func:`mapexrl.registry.weights_tags` of an episode of this run."""
    return registry.weights_tags(method, spec.predictor, spec.policy_dir, map_id)


def run_job(ep: Episode, spec: RunSpec, cfg: Config = Config()) -> dict:
    """Run one episode in this process and write its files; returns the row."""
    if registry.uses_torch(ep.method, spec.predictor):
        import torch  # heavy: only in workers that run a network
        torch.set_num_threads(spec.torch_threads)
    m = _map(ep.map_id, spec.data_dir)
    sim = Simulator(m, registry.make_predictor(spec.predictor, m), cfg)
    precision = registry.predictor_precision(spec.predictor)
    planner = registry.make_planner(ep.method, spec.policy_dir)
    t = time.perf_counter()
    summary = run_episode(sim, planner, ep.start, seed=ep.seed)
    row = {"method": ep.method, "predictor": spec.predictor, "map": ep.map_id,
           "paper_name": m.paper_name or "", "start_index": ep.start_index,
           "start_row": ep.start[0], "start_col": ep.start[1], "seed": ep.seed,
           **{k: v for k, v in summary.items() if k not in ("map", "start_row", "start_col")},
           "wall_time_s": time.perf_counter() - t, "code_version": spec.code_version,
           "library_sha": spec.library_sha, "config_sha": config_sha(cfg),
           "kth": spec.kth, "predictor_precision": precision,
           **weights_tags(ep.method, spec, ep.map_id)}
    folder = Path(spec.out_dir) / "episodes"
    log = sim.log
    atomic_write(folder / f"{ep.key}.npz", lambda tmp: np.savez_compressed(
        open(tmp, "wb"), trajectory=np.asarray(log.trajectory, np.int16).reshape(-1, 2),
        iou_curve=np.asarray(log.iou_curve, np.float64).reshape(-1, 3),
        goals=np.asarray(log.goals, np.int32).reshape(-1, 3)))
    atomic_write_text(folder / f"{ep.key}.json", json.dumps(row, indent=1))
    return row


#: what must be equal for a finished episode to stand for a requested one (besides its file name)
IDENTITY_FIELDS = ("start_row", "start_col", "seed", "predictor", "policy_sha", "predictor_sha",
                   "predictor_precision", "config_sha", "library_sha")


class RunMismatch(ValueError):
    """The output folder holds finished episodes of another run (one-line message)."""


def config_sha(cfg: Config) -> str:
    """Short hash of everything in ``cfg`` that changes an episode (budget, N, reward, ...): not
    the data folder's path, nor how many starts a run asks for."""
    d = cfg.to_dict()
    d.pop("data_dir", None)
    d["evaluation"] = {k: v for k, v in d["evaluation"].items() if k != "starts"}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:12]


def expected_identity(ep: Episode, spec: RunSpec, cfg: Config) -> dict:
    """The :data:`IDENTITY_FIELDS` a row of episode ``ep`` of this run carries."""
    return {"start_row": ep.start[0], "start_col": ep.start[1], "seed": ep.seed,
            "predictor": spec.predictor, **weights_tags(ep.method, spec, ep.map_id),
            "predictor_precision": registry.predictor_precision(spec.predictor),
            "config_sha": config_sha(cfg), "library_sha": spec.library_sha}


def mismatches(out_dir: str | Path, episodes: Iterable[Episode], spec: RunSpec,
               cfg: Config = Config()) -> list[tuple[str, str, object, object]]:
    """Finished episodes in ``out_dir`` with a requested episode's file name that another run
    produced: (key, first differing field, value in the folder, value asked for). A row that
    lacks a field (written before it was recorded) differs in it."""
    folder = Path(out_dir) / "episodes"
    out = []
    for ep in episodes:
        path = folder / f"{ep.key}.json"
        if not path.exists():
            continue
        row = json.loads(path.read_text())
        for field, want in expected_identity(ep, spec, cfg).items():
            if row.get(field) != want:
                out.append((ep.key, field, row.get(field), want))
                break
    return out


def _mismatch_message(out: Path, bad) -> str:
    key, field, have, want = bad[0]
    have = "not recorded" if have is None else repr(have)
    return (f"{out}: {len(bad)} finished episode(s) come from another run ({field} {have} there, "
            f"{want!r} asked; e.g. episodes/{key}.json). Use another --out, or --replace to run "
            f"them again")


def log_invocation(path: str | Path, command: str, n_run: int, n_total: int, wall_s: float) -> bool:
    """Record one evaluation call in ``path`` (``command.txt``) without losing the run that made
    the outputs: a call that ran nothing leaves the file alone; one that ran every episode
    starts it anew; a top-up (some episodes) appends. Returns whether the file changed."""
    path = Path(path)
    if n_run == 0 and path.exists():
        return False
    line = (f"{command}\n  {time.strftime('%Y-%m-%d %H:%M:%S')}: ran {n_run} of {n_total} "
            f"episodes, wall time {wall_s:.1f} s, code version {code_version()}, "
            f"library {library_sha()}\n")
    old = path.read_text() if path.exists() and n_run < n_total else ""
    atomic_write_text(path, old + line)
    return True


def finished(out_dir: str | Path) -> set[str]:
    folder = Path(out_dir) / "episodes"
    return {p.name[:-len(".json")] for p in folder.glob("*.json")} if folder.is_dir() else set()


def load_rows(out_dir: str | Path):
    """All finished rows as a DataFrame."""
    import pandas as pd
    rows = [json.loads(p.read_text()) for p in sorted((Path(out_dir) / "episodes").glob("*.json"))]
    return pd.DataFrame(rows)


def load_episode(out_dir: str | Path, key: str) -> dict:
    """Trajectory, IoU curve and goals of one finished episode."""
    with np.load(Path(out_dir) / "episodes" / f"{key}.npz") as z:
        return {k: z[k] for k in z.files}


def evaluate(episodes: Iterable[Episode], spec: RunSpec, cfg: Config = Config(),
             n_jobs: int = -1, backend: str = "loky", progress: bool = True,
             replace: bool = False):
    """Run the episodes not finished yet; returns the DataFrame of all finished rows
    (``df.attrs["n_run"]``: how many this call ran).

    A finished episode is reused only when it is the same episode of the same run (its start
    cell, seed, predictor, weights, config and library: :func:`mismatches`); otherwise the call
    raises :class:`RunMismatch` before running anything, or with ``replace`` runs those again.
    A call that runs nothing rewrites no file (``config.json``, ``episodes.csv``).

    Args:
        episodes: what to run.
        spec: output folder, predictor, data folder.
        n_jobs: worker processes (-1 = all local cores).
        backend: ``"loky"`` (local processes) or ``"ray"`` (a Ray cluster, optional dependency).
        replace: run again the finished episodes that another run produced.
    """
    from joblib import Parallel, delayed, parallel_config

    out = Path(spec.out_dir)
    episodes = list(episodes)
    if not spec.library_sha:
        spec = dataclasses.replace(spec, library_sha=library_sha())
    bad = mismatches(out, episodes, spec, cfg)
    if bad and not replace:
        raise RunMismatch(_mismatch_message(out, bad))
    out.mkdir(parents=True, exist_ok=True)
    if bad:
        print(f"{len(bad)} finished episode(s) came from another run ({bad[0][1]} differs): "
              f"running them again")
        for key, *_ in bad:
            for suffix in (".json", ".npz"):
                (out / "episodes" / f"{key}{suffix}").unlink(missing_ok=True)
    # half-written files of a run that was killed (a worker's pool torn down mid-write)
    for tmp in (out / "episodes").glob(".*.tmp") if (out / "episodes").is_dir() else ():
        tmp.unlink(missing_ok=True)
    done = finished(out)
    todo = [e for e in episodes if e.key not in done]
    run = asdict(spec)
    for key in ("out_dir", "data_dir", "policy_dir"):  # paths inside the repository are recorded relative to it
        if run[key] and Path(run[key]).resolve().is_relative_to(REPO_ROOT):
            run[key] = str(Path(run[key]).resolve().relative_to(REPO_ROOT))
    if todo or not (out / "config.json").exists():
        atomic_write_text(out / "config.json", json.dumps(
            {"config": cfg.to_dict(), "run": run, "n_episodes_requested": len(done) + len(todo)},
            indent=1))
    if todo:
        if backend == "ray":
            try:
                from ray.util.joblib import register_ray
            except ImportError:
                raise ValueError("--backend ray needs Ray: MAPEXRL_WITH_RAY=1 environment/setup_env.sh "
                                 "(or pip install -r environment/requirements-ray.txt)") from None
            register_ray()
        # Ray's joblib backend returns results only as a list: the bar then moves at the end
        # (finished episodes are still written by the workers as they finish)
        return_as = "generator_unordered" if backend == "loky" else "list"
        with parallel_config(backend=backend, n_jobs=n_jobs):
            jobs = Parallel(return_as=return_as)(delayed(run_job)(e, spec, cfg) for e in todo)
            for _ in tqdm(jobs, total=len(todo), desc=f"episodes ({len(done)} done before)",
                          disable=not progress, unit="ep"):
                pass
    df = load_rows(out)
    if len(df):
        df = df.sort_values(["method", "map", "start_index"]).reset_index(drop=True)
        if todo or not (out / "episodes.csv").exists():
            atomic_write(out / "episodes.csv", lambda tmp: df.to_csv(tmp, index=False))
    df.attrs["n_run"] = len(todo)
    return df


def run_protocol(methods: Sequence[str], maps_: Sequence[Map], out_dir: str | Path,
                 predictor: str = "ensemble", cfg: Config = Config(), kth: bool = True,
                 policy_dir: str | None = None, n_jobs: int = -1, backend: str = "loky",
                 progress: bool = True, replace: bool = False):
    """The evaluation protocol, as the CLI (``evaluate``) and notebook 04 run it: the first
    ``cfg.evaluation.starts`` fixed starts of each map (:func:`load_eval_starts`), every method
    from each, seeded by ``cfg.evaluation.seed``; finished episodes of the same run in
    ``out_dir`` are reused (``replace``: see :func:`evaluate`). Returns this protocol's rows
    (``out_dir`` may hold others; a ``key`` column names each episode's files; ``attrs["n_run"]``
    how many episodes this call ran) and the wall time of the call (s)."""
    starts = load_eval_starts(maps_, n=cfg.evaluation.starts, seed=cfg.evaluation.seed)
    episodes = episodes_for(methods, starts, seed=cfg.evaluation.seed)
    spec = RunSpec(out_dir=str(out_dir), predictor=predictor, data_dir=cfg.data_dir,
                   code_version=code_version(), kth=kth,
                   policy_dir=str(policy_dir) if policy_dir else None, library_sha=library_sha())
    t = time.perf_counter()
    df = evaluate(episodes, spec, cfg, n_jobs=n_jobs, backend=backend, progress=progress,
                  replace=replace)
    wall = time.perf_counter() - t
    keys = {e.key for e in episodes}
    n_run = df.attrs.get("n_run", 0)
    df = df.assign(key=[row_key(r) for r in df.itertuples()]) if len(df) else df.assign(key=[])
    df = df[df["key"].isin(keys)].reset_index(drop=True)
    df.attrs["n_run"] = n_run
    return df, wall
