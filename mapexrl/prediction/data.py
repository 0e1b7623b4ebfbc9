"""Training data for the map predictor: snapshots of observed maps from simulated exploration.

Episodes of several planners from several starts run on *training* maps only (a test map given
here is an error); at every decision the observed map is a candidate snapshot, and per episode the
first decision at or past each coverage level of ``coverages`` is kept, so snapshots spread over
coverage. Everything is stored on the predictor's grid (0.2 m: 2 x 2 blocks of simulator cells):

* input, uint8 [2, h, w]: per block the number (0..4) of occupied and of unknown cells;
* target, uint8 [h, w]: 1 where the block holds a ground-truth wall;
* mask, uint8 [h, w]: the building footprint (where the loss is taken).

One compressed file per (map, data config) lives in the cache folder, named by a hash of the map's
arrays, the data config and :data:`DATA_VERSION`; it is rebuilt only when one of those changes.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..config import NEVER, REPO_ROOT, Config, EpisodeConfig
from ..grid import OCCUPIED, UNKNOWN
from ..maps import Map, sample_starts, split_ids
from ..metrics import coverage
from ..planners import RULES, run_episode
from ..predictors import ObservedOnlyPredictor, fixed_test_double
from ..simulator import Simulator
from ..progress import tqdm
from ..walls import BLOCK, block_count, to_fine  # noqa: F401  (re-exported: the blocking lives in mapexrl.walls)

DATA_VERSION = 1
FACTOR = BLOCK   # the predictor's grid (mapexrl.walls)
DEFAULT_CACHE = REPO_ROOT / "work" / "cache" / "predictor_data"


@dataclass(frozen=True)
class DataConfig:
    planners: tuple[str, ...] = ("nearest", "random", "mapex")
    """Planners whose episodes give snapshots (MapEx runs with the fixed test-double predictor)."""
    starts_per_map: int = 4
    coverages: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    budget_steps: int = 500
    seed: int = 0


def coarse_input(observed: np.ndarray) -> np.ndarray:
    """uint8 [2, h, w]: occupied and unknown cells per 2 x 2 block of the observed map.
    Cells beyond the map's bottom/right edge count as unknown."""
    h, w = observed.shape
    unknown = np.pad(observed == UNKNOWN, ((0, (-h) % FACTOR), (0, (-w) % FACTOR)),
                     constant_values=True)
    occ = block_count(observed == OCCUPIED)
    return np.stack([occ, block_count(unknown[:h + (-h) % FACTOR, :w + (-w) % FACTOR])])


def coarse_target(m: Map) -> tuple[np.ndarray, np.ndarray]:
    """(target, mask) on the predictor grid: any wall per block; building footprint."""
    return ((block_count(m.ground_truth) > 0).astype(np.uint8),
            (block_count(m.building_mask) > 0).astype(np.uint8))


def map_hash(m: Map) -> str:
    h = hashlib.sha256()
    for a in (m.ground_truth, m.valid_space, m.building_mask):
        h.update(np.ascontiguousarray(a).tobytes())
        h.update(str(a.shape).encode())
    return h.hexdigest()[:16]


@dataclass
class MapSnapshots:
    """Snapshots of one map."""

    map_id: str
    inputs: np.ndarray
    """uint8 [S, 2, h, w]"""
    coverage: np.ndarray
    """float32 [S] coverage of each snapshot"""
    target: np.ndarray
    """uint8 [h, w]"""
    mask: np.ndarray
    """uint8 [h, w]"""
    source: str = ""


def _snapshot_episode(m: Map, planner: str, start, seed: int, cfg: DataConfig) -> list:
    sim_cfg = Config(episode=EpisodeConfig(budget_steps=cfg.budget_steps, iou_stop=NEVER))
    predictor = fixed_test_double(m, seed) if planner == "mapex" else ObservedOnlyPredictor()
    sim = Simulator(m, predictor, sim_cfg)
    levels = list(cfg.coverages)
    taken: list = []

    def on_decision(s, d):
        cov = coverage(s.observed, m.valid_space)
        if levels and cov >= levels[0]:
            while levels and cov >= levels[0]:
                levels.pop(0)
            taken.append((cov, coarse_input(s.observed)))

    run_episode(sim, RULES[planner](), start, seed=seed, on_decision=on_decision)
    return taken


def map_snapshots(m: Map, cfg: DataConfig = DataConfig(), cache_dir: Path = DEFAULT_CACHE,
                  source: str = "") -> MapSnapshots:
    """Snapshots of one training map, from the cache when it is up to date."""
    if m.map_id in split_ids("test"):
        raise ValueError(f"map {m.map_id} is a test map: the predictor never trains on test maps")
    key = hashlib.sha256(json.dumps([map_hash(m), asdict(cfg), DATA_VERSION]).encode()).hexdigest()[:16]
    path = Path(cache_dir) / f"{m.map_id}__{key}.npz"
    if path.exists():
        with np.load(path) as z:
            return MapSnapshots(m.map_id, z["inputs"], z["coverage"], z["target"], z["mask"],
                                str(z["source"]))
    rng = np.random.default_rng([cfg.seed, int(map_hash(m)[:8], 16)])
    starts = sample_starts(m, cfg.starts_per_map, seed=int(rng.integers(2 ** 31)))
    snaps = []
    for i, start in enumerate(starts):
        for j, planner in enumerate(cfg.planners):
            snaps += _snapshot_episode(m, planner, start, seed=int(rng.integers(2 ** 31)), cfg=cfg)
    target, mask = coarse_target(m)
    inputs = np.stack([s[1] for s in snaps]) if snaps else np.zeros((0, 2) + target.shape, np.uint8)
    cov = np.array([s[0] for s in snaps], np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, inputs=inputs, coverage=cov, target=target, mask=mask,
                        source=np.array(source))
    os.replace(tmp, path)
    return MapSnapshots(m.map_id, inputs, cov, target, mask, source)


def build_dataset(maps_: Sequence[Map], cfg: DataConfig = DataConfig(),
                  cache_dir: Path = DEFAULT_CACHE, n_jobs: int = -1, progress: bool = True,
                  sources: Sequence[str] | None = None) -> list[MapSnapshots]:
    """Snapshots of every map (cached per map), built in parallel worker processes."""
    from joblib import Parallel, delayed

    test = set(split_ids("test"))
    bad = [m.map_id for m in maps_ if m.map_id in test]
    if bad:
        raise ValueError(f"test maps {bad} passed to the predictor's training data")
    sources = list(sources) if sources is not None else [""] * len(maps_)
    jobs = Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(map_snapshots)(m, cfg, cache_dir, s) for m, s in zip(maps_, sources))
    return list(tqdm(jobs, total=len(maps_), desc="training snapshots", disable=not progress))
