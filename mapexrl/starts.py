"""The fixed evaluation starts: ``mapexrl/data/eval_starts_v<version>.json`` for the KTH maps,
drawn with a seed combined with the map id for any other map (generated stand-ins, your own)."""
from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import Config, EvaluationConfig
from .maps import Map, sample_starts

STARTS_VERSION = 1
#: the protocol's defaults (:class:`mapexrl.config.EvaluationConfig`)
STARTS_SEED = EvaluationConfig.seed
STARTS_PER_MAP = EvaluationConfig.starts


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
