"""Where maps come from: the KTH folder when present, generated floor plans otherwise."""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import pandas as pd

from .config import GridConfig
from .generator import generate_floor_plan
from .maps import (Map, MapsNotFoundError, available_maps, building_of, load_maps, map_from_raw,
                   missing_maps_message, resolve_data_dir, split_ids, start_candidates)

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


def map_table(splits: dict[str, list[Map]]) -> pd.DataFrame:
    """One row per map of ``{split name: maps}``: id, split, paper name, building, size (m),
    rooms, room area (m^2) and start cells (``results/maps.csv``)."""
    return pd.DataFrame([
        {"map": m.map_id, "split": split, "paper name": m.paper_name or "",
         "building": building_of(m.map_id) or "", "height m": round(m.size_m[0], 1),
         "width m": round(m.size_m[1], 1), "rooms": int(m.valid_space.max()),
         "room area m2": round(float(m.rooms.sum()) * m.resolution_m ** 2),
         "start cells": int(start_candidates(m).sum())}
        for split, ms in splits.items() for m in ms])


def gallery_plans(sizes=((13, 40), (22, 60), (30, 103), (44, 133)), seed: int = 500) -> list[Map]:
    """Generated plans of growing size (h, w in metres) for the gallery beside real ones."""
    out = []
    for i, (h, w) in enumerate(sizes):
        plan = generate_floor_plan(seed + i, height_m=h, width_m=w)
        out.append(map_from_raw(plan.map_id, plan.occ_map, plan.valid_space))
    return out


def size_quartiles(maps_: list[Map]) -> list[Map]:
    """Four of ``maps_`` spread over their sizes: the smallest, the thirds, the largest."""
    real = sorted(maps_, key=lambda m: m.shape[0] * m.shape[1])
    return [real[0], real[len(real) // 3], real[2 * len(real) // 3], real[-1]]
