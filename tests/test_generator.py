"""Tests of the procedural KTH-like floor-plan generator (mapexrl.generator)."""
from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy import ndimage

from mapexrl import generator
from mapexrl.generator import generate_dataset, generate_floor_plan, write_mapex

RES = 0.05
SEEDS = list(range(10))
EIGHT = np.ones((3, 3), dtype=bool)
FOUR = ndimage.generate_binary_structure(2, 1)


@functools.lru_cache(maxsize=None)
def plan(seed: int, **kwargs):
    return generate_floor_plan(seed, **kwargs)


def _plan(seed, **kwargs):
    return plan(seed, **kwargs)


def extent_m(valid: np.ndarray) -> tuple[float, float]:
    ys, xs = np.nonzero(valid > 0)
    return (ys.max() - ys.min() + 1) * RES, (xs.max() - xs.min() + 1) * RES


def robot_reachability_problems(occ: np.ndarray, valid: np.ndarray) -> list[int]:
    """Rooms that a 0.3 m-radius robot (walls grown by a 13x13 square) cannot reach from the
    free component holding most room cells; independent of the generator's own check."""
    blocked = ndimage.binary_dilation(occ == 0, structure=np.ones((13, 13), dtype=bool))
    comp, n = ndimage.label(~blocked, structure=EIGHT)
    rooms = valid > 0
    counts = np.bincount(comp[rooms], minlength=n + 1)
    counts[0] = 0
    main = int(np.argmax(counts))
    reached = set(np.unique(valid[(comp == main) & rooms]).tolist())
    return sorted(set(range(1, int(valid.max()) + 1)) - reached)


def reaches_border(occ: np.ndarray, valid: np.ndarray, structure) -> bool:
    comp, _ = ndimage.label(occ == 254, structure=structure)
    border = np.unique(np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]]))
    border = border[border > 0]
    return bool(np.isin(comp[valid > 0], border).any())


# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", SEEDS[:5])
def test_dtypes_and_values(seed):
    p = _plan(seed)
    assert p.occ_map.dtype == np.uint8 and p.valid_space.dtype == np.uint8
    assert p.occ_map.shape == p.valid_space.shape and p.occ_map.ndim == 2
    assert set(np.unique(p.occ_map).tolist()) == {0, 254}
    assert p.map_id == f"gen_{seed:05d}"
    assert (p.valid_space > 0).any()


def test_determinism_same_seed_identical_different_seed_differs():
    a = generate_floor_plan(3)
    b = generate_floor_plan(3)
    assert a.occ_map.tobytes() == b.occ_map.tobytes()
    assert a.valid_space.tobytes() == b.valid_space.tobytes()
    c = generate_floor_plan(3, height_m=20, width_m=60)
    d = generate_floor_plan(3, height_m=20, width_m=60)
    assert np.array_equal(c.occ_map, d.occ_map) and np.array_equal(c.valid_space, d.valid_space)
    e = generate_floor_plan(4, height_m=20, width_m=60)
    assert not np.array_equal(c.occ_map, e.occ_map)
    assert not (a.occ_map.shape == _plan(4).occ_map.shape
                and np.array_equal(a.occ_map, _plan(4).occ_map))


def test_no_global_random_state_used():
    np.random.seed(0)
    a = generate_floor_plan(11, height_m=15, width_m=45)
    np.random.seed(12345)
    np.random.random(100)
    b = generate_floor_plan(11, height_m=15, width_m=45)
    assert np.array_equal(a.occ_map, b.occ_map)


@pytest.mark.parametrize("seed", SEEDS)
def test_drawn_size_within_kth_ranges(seed):
    h, w = extent_m(_plan(seed).valid_space)
    assert 13.0 - 0.1 <= h <= 45.0 + 0.1, h
    assert 40.0 - 0.1 <= w <= 135.0 + 0.1, w


def test_drawn_sizes_vary():
    sizes = {tuple(round(v) for v in extent_m(_plan(s).valid_space)) for s in SEEDS}
    assert len(sizes) >= 8


@pytest.mark.parametrize("hw", [(13, 40), (22.5, 77), (45, 135), (30, 30), (60, 24)])
def test_explicit_size_respected(hw):
    h_req, w_req = hw
    p = _plan(5, height_m=h_req, width_m=w_req)
    h, w = extent_m(p.valid_space)
    assert abs(h - h_req) <= 3.0 and abs(w - w_req) <= 3.0, (h, w)


@pytest.mark.parametrize("seed", SEEDS[:6])
def test_labels_zero_on_walls_and_all_ids_present(seed):
    p = _plan(seed)
    v = p.valid_space
    assert not v[p.occ_map == 0].any()
    n = int(v.max())
    assert n >= 5
    assert np.array_equal(np.unique(v[v > 0]), np.arange(1, n + 1))
    # a margin of outside space: no labels and no walls on the first 1 m of the border
    band = 20
    for edge in (v[:band], v[-band:], v[:, :band], v[:, -band:]):
        assert not edge.any()
    occ = p.occ_map
    for edge in (occ[:band], occ[-band:], occ[:, :band], occ[:, -band:]):
        assert (edge == 254).all()
    # ... and at most ~3 m of it
    ys, xs = np.nonzero(occ == 0)
    assert ys.min() * RES <= 3.2 and xs.min() * RES <= 3.2
    assert (occ.shape[0] - 1 - ys.max()) * RES <= 3.2 and (occ.shape[1] - 1 - xs.max()) * RES <= 3.2


@pytest.mark.parametrize("seed", SEEDS[:6])
def test_walls_are_thin(seed):
    occ = _plan(seed).occ_map
    depth = ndimage.distance_transform_cdt(occ == 0, metric="chessboard")
    # thickest wall <= 7 px (chessboard depth 4); most wall pixels within 3 px of free space
    assert depth.max() <= 4
    assert (occ == 0).mean() < 0.2


@pytest.mark.parametrize("seed", SEEDS + [101, 202])
def test_every_room_reachable_by_robot(seed):
    p = _plan(seed)
    assert robot_reachability_problems(p.occ_map, p.valid_space) == []
    # plain 8-connectivity of all labelled free cells inside the building
    inside = ndimage.binary_fill_holes((p.occ_map == 0) | (p.valid_space > 0))
    comp, _ = ndimage.label((p.occ_map == 254) & inside, structure=EIGHT)
    assert np.unique(comp[p.valid_space > 0]).size == 1


@pytest.mark.parametrize("hw", [(13, 40), (45, 135), (10, 12)])
def test_every_room_reachable_extreme_sizes(hw):
    p = _plan(7, height_m=hw[0], width_m=hw[1])
    assert robot_reachability_problems(p.occ_map, p.valid_space) == []


def test_reachability_check_detects_a_sealed_room():
    p = _plan(2, exterior_doors=0)
    occ, valid = p.occ_map.copy(), p.valid_space.copy()
    k = int(valid.max())   # the last room
    room = valid == k
    ring = ndimage.binary_dilation(room, iterations=8) & ~room
    occ[ring] = 0
    valid[ring] = 0
    assert robot_reachability_problems(occ, valid) != []
    assert generator.check_plan(occ, valid, closed=True) != []


@pytest.mark.parametrize("seed", SEEDS[:8])
def test_outer_wall_closed_without_exterior_doors(seed):
    p = _plan(seed, exterior_doors=0)
    assert p.info["exterior_doors"] == 0
    assert not reaches_border(p.occ_map, p.valid_space, FOUR)
    assert not reaches_border(p.occ_map, p.valid_space, EIGHT)


def test_exterior_doors_open_the_building():
    opened = 0
    for seed in range(6):
        p = _plan(seed, exterior_doors=2)
        assert p.info["exterior_doors"] in (1, 2)
        opened += reaches_border(p.occ_map, p.valid_space, FOUR)
        assert robot_reachability_problems(p.occ_map, p.valid_space) == []
    assert opened == 6


def test_exterior_doors_drawn_when_none():
    drawn = {_plan(s).info["exterior_doors"] for s in SEEDS}
    assert drawn <= {0, 1, 2} and len(drawn) >= 2


def test_layouts_vary():
    layouts = {_plan(s).info["layout"] for s in SEEDS}
    assert len(layouts) >= 3


def test_label_cap(monkeypatch):
    monkeypatch.setattr(generator, "MAX_LABELS", 40)
    p = generate_floor_plan(8, height_m=40, width_m=120)
    assert 1 <= p.valid_space.max() <= 40
    assert np.array_equal(np.unique(p.valid_space[p.valid_space > 0]),
                          np.arange(1, p.valid_space.max() + 1))
    assert robot_reachability_problems(p.occ_map, p.valid_space) == []


def test_largest_plan_fits_uint8_labels():
    # (its generation time is a benchmark figure, not a test)
    p = generate_floor_plan(123, height_m=45, width_m=135)
    assert p.valid_space.max() <= 255


def test_bad_arguments():
    with pytest.raises(ValueError):
        generate_floor_plan(0, height_m=3, width_m=50)
    with pytest.raises(ValueError):
        generate_floor_plan(0, exterior_doors=-1)


def test_write_mapex_round_trip(tmp_path):
    p = _plan(1)
    folder = write_mapex(p, tmp_path)
    assert folder == tmp_path / p.map_id
    for name in ("occ_map.npy", "valid_space.npy", f"{p.map_id}_visualization.png"):
        assert (folder / name).is_file()
    occ = np.load(folder / "occ_map.npy")
    valid = np.load(folder / "valid_space.npy")
    assert occ.dtype == np.uint8 and valid.dtype == np.uint8
    assert np.array_equal(occ, p.occ_map) and np.array_equal(valid, p.valid_space)
    png = (folder / f"{p.map_id}_visualization.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 2_000_000


def test_generate_dataset(tmp_path):
    folders = generate_dataset(tmp_path, 2, seed=40, height_m=14, width_m=42)
    assert [f.name for f in folders] == ["gen_00040", "gen_00041"]
    again = generate_floor_plan(41, height_m=14, width_m=42)
    assert np.array_equal(np.load(folders[1] / "occ_map.npy"), again.occ_map)
    assert np.array_equal(np.load(folders[1] / "valid_space.npy"), again.valid_space)
    assert not np.array_equal(np.load(folders[0] / "occ_map.npy"), again.occ_map)
