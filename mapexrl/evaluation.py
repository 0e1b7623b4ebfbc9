"""The evaluation runner: (method, map, start) episodes in parallel worker processes.

Each finished episode is written at once by its worker, atomically (temporary file, then
``os.replace``): ``<out>/episodes/<method>__<map>__<start>.npz`` (trajectory, IoU curve, goals)
and then ``.json`` (the tidy row); a row's JSON exists only when its episode is complete. A rerun
skips every episode whose row exists, so an interrupted run (Ctrl-C, a killed worker, a stopped
machine) loses no finished episode. ``<out>/episodes.csv`` collects the rows.

Parallelism goes through joblib: ``backend="loky"`` (default, local processes, ``n_jobs=-1`` =
all cores) or ``backend="ray"`` to run the same jobs on a Ray cluster (``pip install ray``;
connect with ``ray.init(address=...)`` or set ``RAY_ADDRESS`` first).
"""
from __future__ import annotations

import functools
import json
import os
import re
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .config import POLICY_FILE, REPO_ROOT, Config
from .maps import Map, load_map, sample_starts

STARTS_VERSION = 1
STARTS_SEED = 20250301
STARTS_PER_MAP = 15


# --- start positions ------------------------------------------------------------------------
def starts_file(version: int = STARTS_VERSION) -> Path:
    return Path(str(resources.files("mapexrl.data").joinpath(f"eval_starts_v{version}.json")))


def draw_eval_starts(maps_: Sequence[Map], n: int = STARTS_PER_MAP, seed: int = STARTS_SEED,
                     cfg: Config = Config()) -> dict:
    """Draw ``n`` starts per map; the map's position in the list does not matter (the seed is
    combined with the map id)."""
    out = {}
    for m in maps_:
        sub = int.from_bytes(m.map_id.encode()[:8].ljust(8, b"\0"), "little") % (2 ** 31)
        out[m.map_id] = sample_starts(m, n, seed=seed + sub, cfg=cfg.starts).tolist()
    return out


def load_eval_starts(maps_: Sequence[Map], n: int = STARTS_PER_MAP, seed: int = STARTS_SEED,
                     version: int = STARTS_VERSION) -> dict[str, np.ndarray]:
    """Starts for each map: the versioned file where it lists the map, drawn otherwise (e.g.
    generated stand-ins or a user's own maps, with ``seed``)."""
    path = starts_file(version)
    stored = json.loads(path.read_text())["maps"] if path.exists() else {}
    out = {}
    missing = [m for m in maps_ if m.map_id not in stored]
    drawn = draw_eval_starts(missing, n, seed) if missing else {}
    for m in maps_:
        cells = np.asarray(stored.get(m.map_id, drawn.get(m.map_id)), dtype=np.int64)[:n]
        bad = [tuple(c) for c in cells if m.ground_truth[c[0], c[1]] or not m.rooms[c[0], c[1]]]
        if bad:
            raise ValueError(f"{path}: starts {bad[:3]} of map {m.map_id} are not free room cells; "
                             f"the map differs from the one the starts were drawn on")
        out[m.map_id] = cells
    return out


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


def episodes_for(methods: Sequence[str], starts: dict[str, np.ndarray], seed: int = 0) -> list[Episode]:
    """Every (method, map, start) combination; the episode seed depends on map and start only,
    so that every method sees the same seed on the same episode."""
    out = []
    for mi, (map_id, cells) in enumerate(starts.items()):
        for i, (r, c) in enumerate(np.asarray(cells)):
            for method in methods:
                out.append(Episode(method, map_id, i, (int(r), int(c)), seed * 100_003 + mi * 1000 + i))
    return out


def code_version() -> str:
    """``git describe`` of the repository (with ``-dirty``), or the package version."""
    try:
        res = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=10)
        if res.returncode == 0 and res.stdout.strip():
            return res.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    from . import __version__
    return __version__


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@functools.lru_cache(maxsize=32)
def _map(map_id: str, data_dir: str | None) -> Map:
    if map_id.startswith("gen_"):
        from .sources import generated_maps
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


@functools.lru_cache(maxsize=64)
def _file_sha(path: str, mtime_ns: int, size: int) -> str:
    import hashlib
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def _sha(paths: Sequence[Path]) -> str:
    """Short content hash of some files ("" when none exists)."""
    parts = [_file_sha(str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in paths if p.is_file()]
    if not parts:
        return ""
    if len(parts) == 1:
        return parts[0]
    import hashlib
    return hashlib.sha256("".join(parts).encode()).hexdigest()[:12]


def weights_tags(method: str, spec: "RunSpec", map_id: str | None = None) -> dict:
    """Content hashes of the weights an episode depends on: the trained policy (for MapExRL,
    No-Pred, Motion Primitive) and the ensemble (for an ``ensemble`` predictor). Stored in each
    row; a finished episode whose weights changed since is run again."""
    from .planners import TRAINED
    tags = {"policy_sha": "", "predictor_sha": ""}
    if method in TRAINED:
        root = Path(spec.policy_dir) if spec.policy_dir else REPO_ROOT / "weights" / "policies"
        tags["policy_sha"] = _sha([root / method / POLICY_FILE])
    if spec.predictor == "ensemble_held_out":  # one ensemble per building: the map's
        from .maps import building_of
        from .prediction.held_out import HELD_OUT_ROOT
        folders = [HELD_OUT_ROOT / str(building_of(map_id) if map_id else None)]
    elif spec.predictor.startswith("ensemble"):
        folders = [Path(spec.predictor.partition(":")[2] or REPO_ROOT / "weights" / "predictor")]
    else:
        folders = []
    if folders:
        tags["predictor_sha"] = _sha([f for folder in folders for f in
                                      [folder / "manifest.json", *sorted(folder.glob("member_*/weights.pt"))]])
    return tags


def run_job(ep: Episode, spec: RunSpec, cfg: Config = Config()) -> dict:
    """Run one episode in this process and write its files; returns the row."""
    from .planners import TRAINED, make_planner, run_episode
    from .predictors import make_predictor
    from .simulator import Simulator

    if spec.predictor.startswith("ensemble") or ep.method in TRAINED:
        import torch
        torch.set_num_threads(spec.torch_threads)
    m = _map(ep.map_id, spec.data_dir)
    sim = Simulator(m, make_predictor(spec.predictor, m), cfg)
    planner = make_planner(ep.method, spec.policy_dir)
    t = time.perf_counter()
    summary = run_episode(sim, planner, ep.start, seed=ep.seed)
    row = {"method": ep.method, "predictor": spec.predictor, "map": ep.map_id,
           "paper_name": m.paper_name or "", "start_index": ep.start_index,
           "start_row": ep.start[0], "start_col": ep.start[1], "seed": ep.seed,
           **{k: v for k, v in summary.items() if k not in ("map", "start_row", "start_col")},
           "wall_time_s": time.perf_counter() - t, "code_version": spec.code_version,
           "kth": spec.kth, "predictor_precision": getattr(sim.predictor, "precision", ""),
           **weights_tags(ep.method, spec, ep.map_id)}
    folder = Path(spec.out_dir) / "episodes"
    log = sim.log
    _atomic_write(folder / f"{ep.key}.npz", lambda tmp: np.savez_compressed(
        open(tmp, "wb"), trajectory=np.asarray(log.trajectory, np.int16).reshape(-1, 2),
        iou_curve=np.asarray(log.iou_curve, np.float64).reshape(-1, 3),
        goals=np.asarray(log.goals, np.int32).reshape(-1, 3)))
    _atomic_write(folder / f"{ep.key}.json",
                  lambda tmp: Path(tmp).write_text(json.dumps(row, indent=1)))
    return row


def stale(out_dir: str | Path, episodes: Iterable[Episode], spec: "RunSpec") -> list[str]:
    """Keys of finished episodes whose recorded weights differ from the current ones (rows
    written before the tags existed carry none and count as current)."""
    folder = Path(out_dir) / "episodes"
    out = []
    for ep in episodes:
        path = folder / f"{ep.key}.json"
        if not path.exists():
            continue
        row = json.loads(path.read_text())
        now = weights_tags(ep.method, spec, ep.map_id)
        if any(k in row and row[k] != v for k, v in now.items()):
            out.append(ep.key)
    return out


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
             n_jobs: int = -1, backend: str = "loky", progress: bool = True):
    """Run the episodes not finished yet; returns the DataFrame of all finished rows.

    Args:
        episodes: what to run.
        spec: output folder, predictor, data folder.
        n_jobs: worker processes (-1 = all local cores).
        backend: ``"loky"`` (local processes) or ``"ray"`` (a Ray cluster, optional dependency).
    """
    from joblib import Parallel, delayed, parallel_config
    from tqdm.auto import tqdm

    out = Path(spec.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    episodes = list(episodes)
    old = stale(out, episodes, spec)
    if old:
        print(f"{len(old)} finished episode(s) were run with other weights: running them again")
        for key in old:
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
    _atomic_write(out / "config.json", lambda tmp: Path(tmp).write_text(json.dumps(
        {"config": cfg.to_dict(), "run": run, "n_episodes_requested": len(done) + len(todo)},
        indent=1)))
    if todo:
        if backend == "ray":
            try:
                from ray.util.joblib import register_ray
            except ImportError:
                raise RuntimeError("backend='ray' needs Ray: pip install 'ray[default]'") from None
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
        _atomic_write(out / "episodes.csv", lambda tmp: df.to_csv(tmp, index=False))
    return df
