"""Floor plans: loading MapEx-format maps, the fixed split, and the start-position sampler.

Coordinates are ``[row, col]`` cells of the simulator grid (0.1 m). A map folder holds
``occ_map.npy`` (uint8, 0 = wall, 254 = not a wall, 0.05 m/px) and ``valid_space.npy`` (uint8
room labels, 0 = outside any room). Loading reduces both 2x2 to 0.1 m (a block with any wall
becomes wall; room label = max of the block), as MapEx does.

The image border is opaque and impassable for every kernel of the library (beams end there,
paths cannot leave the array) but it is not a wall of the ground truth, so it never counts in
the IoU. This is how the three maps whose building is open to the image border
(``splits()["open_to_border"]``) are kept closed without adding walls that a predictor would be
scored on; MapEx's 500 px of free padding is not used (the robot-centred crop pads by itself).

**The exterior** (:func:`exterior_free_space`, ``Map.exterior``) is the free space outside the
building: cells that are neither wall nor room and are 4-connected through such cells to the
image border. Where an outer wall has openings (50037764_PLAN1) the MapEx format leaves it free;
the planner treats it as not drivable and it holds no frontier (the robot stays in the building),
while the LiDAR still sees through it (docs/deviations.md, issue 14).
"""
from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy import ndimage

from .config import DATA_ENV_VAR, GridConfig, StartConfig, resolve_data_dir

WALL_VALUE = 0
FREE_VALUE = 254
REQUIRED_FILES = ("occ_map.npy", "valid_space.npy")


class MapFormatError(ValueError):
    """A map file is missing or not in MapEx format; the message names the file and the problem."""


class MapsNotFoundError(FileNotFoundError):
    """No map folder where maps were expected; the message says where to point the project."""


@dataclass(frozen=True)
class Map:
    """One floor plan on the simulator grid.

    Attributes:
        map_id: folder name of the map (e.g. ``"50052750"``).
        ground_truth: bool [H, W], True where a wall is (the paper's G).
        valid_space: uint8 [H, W] room labels, 0 = not inside a room polygon.
        building_mask: bool [H, W], the building's footprint (rooms, walls and doorways, holes filled).
        resolution_m: metres per cell.
        source: folder the map was read from ("" for maps made in memory).
    """

    map_id: str
    ground_truth: np.ndarray
    valid_space: np.ndarray
    building_mask: np.ndarray
    resolution_m: float = 0.1
    source: str = ""

    @property
    def shape(self) -> tuple[int, int]:
        return self.ground_truth.shape

    @property
    def rooms(self) -> np.ndarray:
        """bool [H, W], True inside a room polygon (valid_space > 0)."""
        return self.valid_space > 0

    @property
    def size_m(self) -> tuple[float, float]:
        """(height, width) of the grid in metres."""
        return self.shape[0] * self.resolution_m, self.shape[1] * self.resolution_m

    @property
    def paper_name(self) -> str | None:
        return splits()["paper_names"].get(self.map_id)

    @functools.cached_property
    def exterior(self) -> np.ndarray:
        """bool [H, W], the free space outside the building (:func:`exterior_free_space`)."""
        return exterior_free_space(self.ground_truth, self.valid_space)


@functools.lru_cache(maxsize=1)
def splits() -> dict:
    """The versioned split (``mapexrl/data/splits.json``): test ids in the paper's Map 1..5 order,
    train ids, paper names, buildings, and the maps open to the image border."""
    with resources.files("mapexrl.data").joinpath("splits.json").open() as f:
        return json.load(f)


def split_ids(split: str) -> list[str]:
    """Map ids of ``"train"``, ``"test"`` or ``"all"`` (train then test)."""
    s = splits()
    if split == "all":
        return list(s["train"]) + list(s["test"])
    if split not in ("train", "test"):
        raise ValueError(f"unknown split {split!r}: expected 'train', 'test' or 'all'")
    return list(s[split])


def building_of(map_id: str) -> str | None:
    """Building id of a KTH map (floors of one building share it), None for other maps."""
    for building, ids in splits()["buildings"].items():
        if map_id in ids:
            return building
    return None


def available_maps(data_dir: str | os.PathLike | None = None) -> list[str]:
    """Ids of the map folders (those holding both required files) under the data folder, sorted."""
    root = resolve_data_dir(data_dir)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir()
                  if p.is_dir() and all((p / f).is_file() for f in REQUIRED_FILES))


def incomplete_map_folders(data_dir: str | os.PathLike | None = None) -> list[tuple[Path, str]]:
    """Folders under the data folder that hold some but not all of :data:`REQUIRED_FILES`, with
    the first missing file's name: half-copied maps, which ``"*"`` must not skip in silence."""
    root = resolve_data_dir(data_dir)
    if not root.is_dir():
        return []
    out = []
    for p in sorted(root.iterdir()):
        have = [(p / f).is_file() for f in REQUIRED_FILES] if p.is_dir() else []
        if any(have) and not all(have):
            out.append((p, REQUIRED_FILES[have.index(False)]))
    return out


def _read_array(path: Path) -> np.ndarray:
    if not path.is_file():
        raise MapFormatError(f"{path}: file not found (a MapEx map folder holds "
                             f"{' and '.join(REQUIRED_FILES)})")
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for a corrupt or foreign file
        raise MapFormatError(f"{path}: not a readable NumPy .npy file ({exc})") from None
    if not isinstance(arr, np.ndarray):
        raise MapFormatError(f"{path}: expected one array, found {type(arr).__name__}")
    if arr.ndim != 2:
        raise MapFormatError(f"{path}: expected a 2-D array, found shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise MapFormatError(f"{path}: dtype {arr.dtype}, expected uint8")
    return arr


def validate_raw(occ: np.ndarray, valid: np.ndarray, occ_path: str | Path = "occ_map.npy",
                 valid_path: str | Path = "valid_space.npy") -> None:
    """Check a pair of raw MapEx arrays; raise :class:`MapFormatError` naming the file."""
    bad = ~np.isin(occ, (WALL_VALUE, FREE_VALUE))
    if bad.any():
        examples = ", ".join(str(v) for v in np.unique(occ[bad])[:5])
        raise MapFormatError(f"{occ_path}: {int(bad.sum())} cells hold values other than "
                             f"{{0, 254}} (e.g. {examples})")
    if occ.shape != valid.shape:
        raise MapFormatError(f"{valid_path}: shape {valid.shape} does not match "
                             f"{Path(occ_path).name} shape {occ.shape}")
    if not (valid > 0).any():
        raise MapFormatError(f"{valid_path}: no room labels (all cells are 0): empty building")
    if not (occ == WALL_VALUE).any():
        raise MapFormatError(f"{occ_path}: no wall cells: empty building")
    if not ((valid > 0) & (occ == FREE_VALUE)).any():
        raise MapFormatError(f"{valid_path}: every room cell is a wall in {Path(occ_path).name}: "
                             f"empty building")


def reduce_raw(occ: np.ndarray, valid: np.ndarray, factor: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Block-reduce raw arrays by ``factor``: a block with any wall is wall, label = block max.

    Odd sizes are padded at the bottom/right with not-wall, label 0.
    Returns (ground_truth bool, valid_space uint8).
    """
    h, w = occ.shape
    ph, pw = (-h) % factor, (-w) % factor
    wall = np.pad(occ == WALL_VALUE, ((0, ph), (0, pw)), constant_values=False)
    lab = np.pad(valid, ((0, ph), (0, pw)), constant_values=0)
    H, W = wall.shape[0] // factor, wall.shape[1] // factor
    wall = wall.reshape(H, factor, W, factor).any(axis=(1, 3))
    lab = lab.reshape(H, factor, W, factor).max(axis=(1, 3)).astype(np.uint8)
    return wall, lab


def building_footprint(ground_truth: np.ndarray, valid_space: np.ndarray) -> np.ndarray:
    """Rooms, the walls that touch them and the doorways between them, with holes filled."""
    rooms = valid_space > 0
    near_rooms = ndimage.binary_dilation(rooms, structure=np.ones((7, 7), bool))
    body = rooms | (ground_truth & near_rooms)
    body = ndimage.binary_closing(body, structure=np.ones((3, 3), bool), iterations=3,
                                  border_value=0)
    return ndimage.binary_fill_holes(body | rooms)


def exterior_free_space(ground_truth: np.ndarray, valid_space: np.ndarray) -> np.ndarray:
    """bool [H, W]: cells that are neither wall nor room and are 4-connected, through such
    cells, to the image border (the free space outside the building; empty for a building whose
    outer wall is closed or whose rooms reach the border)."""
    outside = ~np.asarray(ground_truth, bool) & (np.asarray(valid_space) == 0)
    labels, _ = ndimage.label(outside)
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    border = np.unique(border[border > 0])
    return np.isin(labels, border)


def map_from_raw(map_id: str, occ: np.ndarray, valid: np.ndarray, grid: GridConfig = GridConfig(),
                 source: str = "") -> Map:
    """Build a :class:`Map` from raw MapEx arrays (validated, then reduced to the grid)."""
    validate_raw(occ, valid, Path(source or map_id) / "occ_map.npy",
                 Path(source or map_id) / "valid_space.npy")
    ground_truth, valid_space = reduce_raw(occ, valid, grid.reduction)
    return Map(map_id=map_id, ground_truth=ground_truth, valid_space=valid_space,
               building_mask=building_footprint(ground_truth, valid_space),
               resolution_m=grid.resolution_m, source=source)


def missing_maps_message(root: Path, map_id: str | None = None) -> str:
    what = f"map {map_id!r} not found" if map_id else "no maps found"
    return (f"{what} in {root}. Point the project at a folder of maps in MapEx format "
            f"(one sub-folder per map holding occ_map.npy and valid_space.npy), e.g. the "
            f"kth_test_maps/ folder of a MapEx clone: pass --data DIR or set {DATA_ENV_VAR}=DIR. "
            f"Without KTH maps, generated floor plans can be used (mapexrl.generator).")


def load_map(map_id_or_path: str | os.PathLike, data_dir: str | os.PathLike | None = None,
             grid: GridConfig = GridConfig()) -> Map:
    """Load one map by id (a folder under the data folder) or by the path of its folder."""
    candidate = Path(map_id_or_path)
    if candidate.is_dir():
        folder = candidate
    else:
        root = resolve_data_dir(data_dir)
        folder = root / str(map_id_or_path)
        if not folder.is_dir():
            raise MapsNotFoundError(missing_maps_message(root, str(map_id_or_path)))
    occ = _read_array(folder / "occ_map.npy")
    valid = _read_array(folder / "valid_space.npy")
    return map_from_raw(folder.name, occ, valid, grid, source=str(folder))


def load_maps(maps: str | list[str] = "all", data_dir: str | os.PathLike | None = None,
              grid: GridConfig = GridConfig()) -> list[Map]:
    """Load a split (``"train"``, ``"test"``, ``"all"``), a list of ids, or every folder (``"*"``)."""
    root = resolve_data_dir(data_dir)
    if maps == "*":
        ids = available_maps(root)
        broken = incomplete_map_folders(root)
        if broken:
            folder, missing = broken[0]
            raise MapFormatError(f"{folder}: {missing} missing (a MapEx map folder holds "
                                 f"{' and '.join(REQUIRED_FILES)})"
                                 + (f"; {len(broken) - 1} more such folder(s)" if len(broken) > 1 else ""))
        if not ids:
            raise MapsNotFoundError(missing_maps_message(root))
    elif isinstance(maps, str):
        ids = split_ids(maps)
    else:
        ids = list(maps)
    return [load_map(i, root, grid) for i in ids]


def traversable_region(m: Map, inflation_cells: int = 1) -> np.ndarray:
    """bool [H, W]: the main connected free region of the building.

    Walls are inflated as the planner inflates them; of the 4-connected components of the
    remaining space, the one holding the most room cells is returned.
    """
    k = 2 * inflation_cells + 1
    blocked = ndimage.binary_dilation(m.ground_truth, structure=np.ones((k, k), bool))
    labels, n = ndimage.label(~blocked)
    if n == 0:
        raise MapFormatError(f"{m.source or m.map_id}: no free space left after inflating walls")
    counts = np.bincount(labels[m.rooms & ~blocked], minlength=n + 1)
    counts[0] = 0
    return labels == int(counts.argmax())


def start_candidates(m: Map, cfg: StartConfig = StartConfig()) -> np.ndarray:
    """bool [H, W]: cells a start may be drawn from (free, in a room, far enough from walls,
    in the main connected region)."""
    wall_dist_m = ndimage.distance_transform_edt(~m.ground_truth) * m.resolution_m
    return (m.rooms & ~m.ground_truth & (wall_dist_m >= cfg.min_wall_distance_m - 1e-9)
            & traversable_region(m))


def sample_starts(m: Map, n: int, seed: int, cfg: StartConfig = StartConfig()) -> np.ndarray:
    """Draw ``n`` distinct start cells, int64 [n, 2] as ``[row, col]``, from a seeded generator."""
    cand = np.flatnonzero(start_candidates(m, cfg))
    if len(cand) < n:
        raise ValueError(f"map {m.map_id}: only {len(cand)} start cells available, {n} requested")
    rng = np.random.default_rng(seed)
    flat = rng.choice(cand, size=n, replace=False)
    return np.stack(np.unravel_index(flat, m.shape), axis=1).astype(np.int64)
