"""The paired differences of mapexrl.diagnostics (results/diagnostics/paired.md)."""
import numpy as np
import pandas as pd
import pytest

from mapexrl.diagnostics import pairs
from mapexrl.tables import mean_ci


def _rows(method, rewards, maps=("a", "b")):
    return pd.DataFrame([{"method": method, "map": m, "start_index": i, "reward": r}
                         for m in maps for i, r in enumerate(rewards)])


def test_paired_table_pairs_by_map_and_start(tmp_path):
    a = _rows("mapexrl", [10.0, 20.0, 30.0])
    b = _rows("mapex", [5.0, 25.0, 20.0])
    folder = tmp_path / "old"
    folder.mkdir()
    _rows("tools.diagnostic_planners:UtilityGreedy", [1.0, 2.0, 3.0]).to_csv(folder / "episodes.csv", index=False)
    rows = pd.concat([a, b, pairs.load_episodes([folder, tmp_path / "absent"])])
    assert set(rows["method"]) == {"mapexrl", "mapex", "utility_greedy"}  # legacy names made current
    table = pairs.paired_table({"here": rows}, [("mapexrl", "mapex"), ("utility_greedy", "mapex"),
                                                 ("no_pred", "mapex")])
    assert list(table["difference"]) == ["mapexrl − mapex", "utility_greedy − mapex"]  # no_pred absent
    mean, ci, n = mean_ci([5.0, -5.0, 10.0] * 2)
    r = table.iloc[0]
    assert r["n"] == n == 6 and r["mean"] == pytest.approx(mean) and r["ci95"] == pytest.approx(ci)
    assert r["percent of b"] == pytest.approx(100 * mean / np.mean([5.0, 25.0, 20.0]))


def test_relabel_a_folder(tmp_path):
    folder = tmp_path / "ckpt"
    folder.mkdir()
    _rows("mapexrl", [1.0]).to_csv(folder / "episodes.csv", index=False)
    assert set(pairs.load_episodes([folder], {folder: "ckpt8000"})["method"]) == {"ckpt8000"}
