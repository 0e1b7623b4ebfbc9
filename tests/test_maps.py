import numpy as np
import pytest

from mapexrl import maps
from mapexrl.config import DATA_ENV_VAR, resolve_data_dir
from tests.conftest import requires_kth


def write_map(folder, occ, valid):
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / "occ_map.npy", occ)
    np.save(folder / "valid_space.npy", valid)
    return folder


def good_raw(h=40, w=60):
    occ = np.full((h, w), 254, np.uint8)
    occ[5, 5:55] = 0
    occ[35, 5:55] = 0
    occ[5:36, 5] = 0
    occ[5:36, 54] = 0
    valid = np.zeros((h, w), np.uint8)
    valid[6:35, 6:54] = 1
    return occ, valid


def test_split_is_fixed_and_disjoint():
    s = maps.splits()
    assert len(s["test"]) == 5 and len(s["train"]) == 9
    assert not set(s["test"]) & set(s["train"])
    assert s["test"][0] == "50052750" and s["test"][4] == "50015848"
    assert [s["paper_names"][i] for i in s["test"]] == [f"Map {k}" for k in range(1, 6)]
    for test_id in s["test"]:  # every test map has a training sibling (SPEC section 1)
        b = maps.building_of(test_id)
        assert set(s["buildings"][b]) & set(s["train"])
    with pytest.raises(ValueError, match="unknown split"):
        maps.split_ids("validation")


def test_reduce_any_wall_and_label_max():
    occ = np.full((4, 5), 254, np.uint8)
    occ[0, 0] = 0
    valid = np.zeros((4, 5), np.uint8)
    valid[2, 2] = 3
    valid[3, 3] = 7
    wall, lab = maps.reduce_raw(occ, valid, 2)
    assert wall.shape == (2, 3)  # odd width padded
    assert wall.tolist() == [[True, False, False], [False, False, False]]
    assert lab[1, 1] == 7


def test_load_from_folder_and_env(tmp_path, monkeypatch):
    occ, valid = good_raw()
    write_map(tmp_path / "mine", occ, valid)
    m = maps.load_map(tmp_path / "mine")
    assert m.shape == (20, 30) and m.ground_truth.dtype == bool
    assert m.ground_truth[2, 2:27].all()
    monkeypatch.setenv(DATA_ENV_VAR, str(tmp_path))
    assert resolve_data_dir() == tmp_path
    assert maps.available_maps() == ["mine"]
    assert maps.load_map("mine").map_id == "mine"
    # a MapEx clone: the folder holding kth_test_maps/
    write_map(tmp_path / "clone" / "kth_test_maps" / "x", occ, valid)
    assert resolve_data_dir(tmp_path / "clone") == tmp_path / "clone" / "kth_test_maps"


@pytest.mark.parametrize("case, pattern", [
    ("missing", r"occ_map\.npy: file not found"),
    ("dtype", r"occ_map\.npy: dtype float64, expected uint8"),
    ("values", r"occ_map\.npy: 1 cells hold values other than \{0, 254\} \(e\.g\. 17\)"),
    ("shape", r"valid_space\.npy: shape \(40, 61\) does not match"),
    ("empty", r"valid_space\.npy: no room labels .*empty building"),
    ("notnpy", r"occ_map\.npy: not a readable NumPy \.npy file"),
    ("ndim", r"occ_map\.npy: expected a 2-D array"),
])
def test_loader_errors_name_file_and_problem(tmp_path, case, pattern):
    occ, valid = good_raw()
    folder = tmp_path / case
    write_map(folder, occ, valid)
    if case == "missing":
        (folder / "occ_map.npy").unlink()
    elif case == "dtype":
        np.save(folder / "occ_map.npy", occ.astype(np.float64))
    elif case == "values":
        occ[3, 3] = 17
        np.save(folder / "occ_map.npy", occ)
    elif case == "shape":
        np.save(folder / "valid_space.npy", np.zeros((40, 61), np.uint8))
    elif case == "empty":
        np.save(folder / "valid_space.npy", np.zeros_like(valid))
    elif case == "notnpy":
        (folder / "occ_map.npy").write_text("this is not an array")
    elif case == "ndim":
        np.save(folder / "occ_map.npy", occ[None])
    with pytest.raises(maps.MapFormatError, match=pattern) as info:
        maps.load_map(folder)
    assert str(folder) in str(info.value)


def test_missing_map_message(tmp_path):
    with pytest.raises(maps.MapsNotFoundError, match="MAPEXRL_DATA"):
        maps.load_map("nope", data_dir=tmp_path)
    with pytest.raises(maps.MapsNotFoundError, match="generated floor plans"):
        maps.load_maps("*", data_dir=tmp_path / "absent")


def test_start_sampler_constraints_and_seed(tmp_path):
    occ, valid = good_raw(80, 120)
    m = maps.load_map(write_map(tmp_path / "box", occ, valid))
    a = maps.sample_starts(m, 15, seed=3)
    b = maps.sample_starts(m, 15, seed=3)
    c = maps.sample_starts(m, 15, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert len({tuple(x) for x in a}) == 15
    from scipy import ndimage
    dist = ndimage.distance_transform_edt(~m.ground_truth) * m.resolution_m
    for r, cc in a:
        assert m.rooms[r, cc] and not m.ground_truth[r, cc] and dist[r, cc] >= 0.3 - 1e-9
    with pytest.raises(ValueError, match="start cells available"):
        maps.sample_starts(m, 10**6, seed=0)


def test_start_sampler_keeps_to_main_region(tmp_path):
    occ, valid = good_raw(80, 120)
    occ[60:70, 100:110] = 254
    occ[58, 98:112] = 0
    occ[71, 98:112] = 0
    occ[58:72, 98] = 0
    occ[58:72, 111] = 0
    valid[59:71, 99:111] = 2  # a sealed room: never a start
    m = maps.load_map(write_map(tmp_path / "two", occ, valid))
    starts = maps.sample_starts(m, 40, seed=0)
    assert not (m.valid_space[starts[:, 0], starts[:, 1]] == 2).any()


@requires_kth
def test_kth_maps_load():
    ms = maps.load_maps("all")
    assert len(ms) == 14
    for m in ms:
        assert m.resolution_m == 0.1
        assert m.ground_truth.any() and m.rooms.any()
        assert m.building_mask[m.rooms].all()
        assert len(maps.sample_starts(m, 15, seed=0)) == 15
    big = maps.load_map("50015848")
    assert big.shape == (440, 1321)
    assert big.paper_name == "Map 5"


def test_exterior_is_outside_free_space_connected_to_the_border(rng):
    from mapexrl import reference
    from tests.conftest import corridor_map, leaky_map
    m, _, opening = leaky_map()
    ext = m.exterior
    assert np.array_equal(ext, maps.exterior_free_space(m.ground_truth, m.valid_space))
    assert np.array_equal(ext, reference.exterior_free_space(m.ground_truth, m.valid_space))
    assert ext[0, 0] and ext[60, 60] and ext[50, opening].all()  # outside, and the gap itself
    assert not ext[30, 55]                     # the doorway between rooms is not room, not outside
    assert not (ext & (m.rooms | m.ground_truth)).any()
    closed, _ = corridor_map()                 # walls all round: nothing outside
    assert not closed.exterior.any()
    for _ in range(5):                         # random maps against the slow reference
        walls = rng.random((30, 40)) < 0.3
        valid = (rng.random((30, 40)) < 0.3).astype(np.uint8)
        assert np.array_equal(maps.exterior_free_space(walls, valid),
                              reference.exterior_free_space(walls, valid))
