"""Where maps come from: the KTH folder when present, generated floor plans otherwise."""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from .config import GridConfig
from .generator import generate_floor_plan
from .maps import (Map, MapsNotFoundError, available_maps, load_maps, map_from_raw,
                   missing_maps_message, resolve_data_dir, split_ids)

#: Seeds of the generated stand-ins for each split (disjoint, so no generated test plan is
#: ever a training plan).
GENERATED_SEEDS = {"train": range(0, 9), "test": range(10_000, 10_005)}

#: Sizes (h, w in metres) of the generated stand-ins for the test split, echoing the sizes of
#: the paper's Map 1..5, so a run without KTH data still spans small to largest.
GENERATED_TEST_SIZES = [(32.5, 42.8), (21.0, 135.0), (32.5, 42.8), (30.0, 103.0), (44.0, 133.0)]


@dataclass(frozen=True)
class MapSet:
    maps: list[Map]
    kth: bool
    """True when the maps are the real KTH floor plans, False for generated stand-ins."""
    origin: str


def generated_map(seed: int, grid: GridConfig = GridConfig()) -> Map:
    """The generated floor plan of ``seed`` (default size) as a map."""
    plan = generate_floor_plan(seed)
    return map_from_raw(plan.map_id, plan.occ_map, plan.valid_space, grid)


def generated_maps(split: str, grid: GridConfig = GridConfig()) -> list[Map]:
    """Generated stand-ins for a split (seeded, identical on every machine)."""
    if split == "all":
        return generated_maps("train", grid) + generated_maps("test", grid)
    out = []
    for i, seed in enumerate(GENERATED_SEEDS[split]):
        size = GENERATED_TEST_SIZES[i] if split == "test" else (None, None)
        plan = generate_floor_plan(seed, height_m=size[0], width_m=size[1])
        out.append(map_from_raw(plan.map_id, plan.occ_map, plan.valid_space, grid))
    return out


def maps_for(split: str, data_dir: str | os.PathLike | None = None, allow_generated: bool = True,
             grid: GridConfig = GridConfig(), announce: bool = True) -> MapSet:
    """The maps of ``split``: KTH when every map of the split is in the data folder, else (when
    allowed) generated stand-ins, announced loudly on stderr."""
    root = resolve_data_dir(data_dir)
    have = set(available_maps(root))
    ids = split_ids(split)
    if set(ids) <= have:
        return MapSet(load_maps(ids, root, grid), kth=True, origin=str(root))
    if not allow_generated:
        missing = sorted(set(ids) - have)
        raise MapsNotFoundError(missing_maps_message(root, ", ".join(missing)))
    if announce:
        bar = "!" * 78
        print(f"{bar}\n!! KTH maps not found in {root}\n!! Running on GENERATED floor plans "
              f"instead: numbers are NOT comparable to the paper.\n!! Set MAPEXRL_DATA to the "
              f"kth_test_maps/ folder of a MapEx clone for the real data.\n{bar}",
              file=sys.stderr)
    return MapSet(generated_maps(split, grid), kth=False, origin="generated")
