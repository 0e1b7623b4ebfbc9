"""User-study protocol: start sets, the study session logic (no browser), saving, Table I."""
import json
import math

import numpy as np
import pandas as pd
import pytest

from mapexrl import tables, user_study as us
from mapexrl.predictors import ObservedOnlyPredictor

from .conftest import corridor_map


def _session(**kw):
    m, start = corridor_map()
    return us.StudySession(m, ObservedOnlyPredictor(), start, participant="p 1/x", map_label="Map 1", **kw)


def test_study_start_sets_are_distinct_free_and_versioned(small_map):
    d = us.draw_study_starts([small_map], groups=3, seed=5)
    a, b = np.asarray(d["rounds_1_2"][small_map.map_id]), np.asarray(d["round_3"][small_map.map_id])
    assert a.shape == b.shape == (3, 2)
    assert not set(map(tuple, a)) & set(map(tuple, b))
    assert not small_map.ground_truth[a[:, 0], a[:, 1]].any()
    assert d == us.draw_study_starts([small_map], groups=3, seed=5)
    stored = json.loads(us.starts_file().read_text())
    assert set(stored["sets"]) == {"rounds_1_2", "round_3"}
    for cells in stored["sets"]["round_3"].values():
        assert len(cells) == us.GROUPS


def test_study_maps_are_paper_maps_1_2_4():
    fake = [type("M", (), {"map_id": f"m{i}"})() for i in range(5)]
    assert [(m.map_id, label) for m, label in us.study_maps(fake)] == \
        [("m0", "Map 1"), ("m1", "Map 2"), ("m3", "Map 4")]
    with pytest.raises(ValueError, match="5 test maps"):
        us.study_maps(fake[:4])


def test_session_choose_updates_maps_budget_and_reward():
    s = _session()
    assert not s.done and len(s.frontiers) > 0
    known_before = int((s.observed != 0.5).sum())
    budget_before = s.remaining_budget
    s.choose(0)
    assert s.remaining_budget < budget_before
    assert int((s.observed != 0.5).sum()) > known_before
    assert s.choices[0]["remaining_budget"] == budget_before
    assert math.isclose(s.reward, s.iou * 1000 + s.remaining_budget)
    with pytest.raises(ValueError, match="not on offer"):
        s.choose(len(s.frontiers) + 3)


def test_click_picks_the_nearest_frontier_within_radius():
    s = _session()
    f = s.frontiers
    assert s.click(f[-1][0] + 1, f[-1][1]) == len(f) - 1
    assert s.click(-10_000, -10_000) is None


def test_session_plays_to_the_end_and_saves(tmp_path):
    s = _session(round_=3)
    with pytest.raises(RuntimeError, match="not finished"):
        s.save(tmp_path)
    n = 0
    while not s.done:
        s.choose(0)
        n += 1
        assert n < 200
    with pytest.raises(RuntimeError, match="ended"):
        s.choose(0)
    path = s.save(tmp_path)
    rec = json.loads(path.read_text())
    assert rec["round"] == 3 and rec["map_label"] == "Map 1" and rec["done"]
    assert len(rec["choices"]) == n
    assert rec["trajectory"][0] == list(s.sim.start)
    assert math.isclose(rec["reward_user_study"], rec["final_iou"] * 1000 + rec["remaining_budget"])
    assert path.parent == tmp_path and "p-1-x" in path.name  # the name made file-safe
    rows = us.load_sessions(tmp_path)
    assert list(rows["row"]) == ["Human (ours) R3"]
    assert math.isclose(rows["reward_user_study"][0], rec["reward_user_study"])


def test_same_choices_same_session():
    a, b = _session(), _session()
    for s in (a, b):
        for _ in range(3):
            if not s.done:
                s.choose(len(s.frontiers) - 1)
    assert a.record()["trajectory"] == b.record()["trajectory"]


def test_a_stopped_session_is_saved_but_not_scored(tmp_path):
    s = _session()
    s.choose(0)
    s.give_up()
    rec = s.record()
    assert s.done and rec["stopped"] and rec["end_reason"] == "stopped"
    s.save(tmp_path)
    assert len(us.load_sessions(tmp_path)) == 0  # stopping early keeps the budget: no score


def test_load_sessions_filters_map_predictor_start(tmp_path):
    m, start = corridor_map()
    s = us.StudySession(m, ObservedOnlyPredictor(), start, round_=1, predictor_name="observed")
    while not s.done:
        s.choose(0)
    s.save(tmp_path)
    starts = {"rounds_1_2": {m.map_id: [list(start)]}, "round_3": {m.map_id: [[1, 1]]}}
    ok = dict(maps_={m.map_id: "Map 4"}, predictor="observed", starts=starts, budget=500)
    rows = us.load_sessions(tmp_path, **ok)
    assert list(rows["map"]) == ["Map 4"]
    for bad in (dict(maps_={"other": "Map 1"}), dict(predictor="ensemble"), dict(budget=100),
                dict(starts={"rounds_1_2": {m.map_id: [[1, 1]]}, "round_3": {}})):
        assert len(us.load_sessions(tmp_path, **{**ok, **bad})) == 0, bad


def test_load_sessions_names_a_bad_file(tmp_path):
    (tmp_path / "broken.json").write_text('{"done": true}')
    with pytest.raises(ValueError, match="broken.json"):
        us.load_sessions(tmp_path)
    assert len(us.load_sessions(tmp_path / "none")) == 0


def test_study_episodes_and_table1_rows():
    m, start = corridor_map()
    starts = {"rounds_1_2": {m.map_id: np.array([start, start])}, "round_3": {m.map_id: np.array([start])}}
    eps = us.study_episodes(["mapex", "nearest"], starts)
    assert [len(v) for v in eps.values()] == [4, 2]
    rows = pd.DataFrame({"method": ["mapex", "nearest"], "map": [m.map_id] * 2, "start_index": [0, 0],
                         "reward_user_study": [900.0, 800.0], "final_iou": [0.8, 0.7],
                         "remaining_budget": [100, 100], "end_reason": ["iou", "budget"]})
    t = us.table1_rows(rows, "round_3", {m.map_id: "Map 4"})
    assert list(t["row"]) == ["mapex R3", "nearest R3"] and set(t["map"]) == {"Map 4"}
    s = tables.summarise_table1(t).set_index(["row", "map"])
    assert s.loc[("mapex R3", "Map 4")]["paper_mean"] == 875


def test_study_view_figure(tmp_path):
    s = _session()
    s.choose(0)
    path = tmp_path / "view.png"
    us.draw_study_view(s, path)
    assert path.stat().st_size > 10_000


def test_study_app_builds_and_plays_without_a_browser(tmp_path):
    pytest.importorskip("ipywidgets")
    app = us.StudyApp(_session(), sessions_dir=tmp_path)
    assert len(app.buttons.children) == len(app.session.frontiers) > 0
    assert app.image.value[:4] == b"\x89PNG"
    app.buttons.children[0].click()
    assert len(app.session.choices) == 1
    app._stop()
    assert app.session.done and list(tmp_path.glob("*.json"))
    assert "Stopped" in app.status.value and app.buttons.children == ()


def test_study_app_ignores_a_stale_click(tmp_path):
    pytest.importorskip("ipywidgets")
    app = us.StudyApp(_session(), sessions_dir=tmp_path)
    old = app.buttons.children[0]
    old.click()
    assert len(app.session.choices) == 1
    old.click()  # a click queued on the previous decision's button
    assert len(app.session.choices) == 1


# --- Table I ---------------------------------------------------------------------------------
def test_table1_by_hand():
    rows = pd.DataFrame({"row": ["mapex R1&2"] * 4 + ["Human (ours) R1"] * 2,
                         "map": ["Map 1", "Map 1", "Map 2", "Map 4", "Map 1", "Map 1"],
                         "reward_user_study": [1000.0, 1200.0, 800.0, 700.0, 900.0, 950.0]})
    s = tables.summarise_table1(rows).set_index(["row", "map"])
    m1 = s.loc[("mapex R1&2", "Map 1")]
    # mean 1100, s = 141.42, t(0.975, 1) = 12.706 -> half-width 12.706 * 141.42 / sqrt(2) = 1270.6
    assert m1["mean"] == 1100.0 and m1["n"] == 2
    assert math.isclose(m1["ci95"], 1270.6, rel_tol=1e-3)
    assert m1["paper_mean"] == 1071 and m1["paper_ci95"] == 770
    comb = s.loc[("mapex R1&2", "Combined")]
    # 1000, 1200, 800, 700: mean 925, s = 221.74, t(0.975, 3) = 3.1824 -> 352.8
    assert comb["mean"] == 925.0 and math.isclose(comb["ci95"], 352.8, rel_tol=1e-3)
    assert math.isnan(s.loc[("mapex R1&2", "Map 2")]["ci95"])
    assert math.isnan(s.loc[("Human (ours) R1", "Map 1")]["paper_mean"])
    md = tables.markdown_table1(tables.summarise_table1(rows))
    assert "Human R1 *(quoted)*" in md and "1156 ± 32" in md
    assert "MapEx R1&2 | 1100 ± 1271" in md
    assert "MapExRL R3 (not run)" in md and "956 ± 164" in md
    assert "Human (ours) R1" in md


def test_latex_table2_has_ours_and_the_papers():
    rows = pd.DataFrame({"method": ["mapex"] * 2, "map": ["50052750"] * 2,
                         "reward": [700.0, 720.0], "final_iou": [0.95, 0.97]})
    tex = tables.latex_table2(tables.summarise(rows))
    assert tex.startswith(r"\begin{tabular}") and r"\bottomrule" in tex
    assert r"MapEx & 710$\pm$127, 0.96" in tex
    assert r"\quad paper & 715$\pm$40, 0.96" in tex


def test_improvements_over_every_method_by_hand():
    rows = pd.DataFrame({"method": ["mapexrl", "mapexrl", "nearest", "nearest"],
                         "map": ["50052750"] * 4, "reward": [600.0, 600.0, 400.0, 400.0],
                         "final_iou": [0.9] * 4})
    imp = tables.improvements(tables.summarise(rows), every_method=True)
    r = imp[imp.comparison == "MapExRL over Nearest Frontier, Map 1"].iloc[0]
    assert math.isclose(r.ours_percent, 50.0) and not r.quoted
    assert math.isclose(r.paper_percent, 100.0 * (726 / 482 - 1))
    assert imp.quoted.sum() == 4


def test_latex_escapes_map_ids():
    rows = pd.DataFrame({"method": ["mapex"] * 2, "map": ["gen_1_x"] * 2,
                         "reward": [1.0, 2.0], "final_iou": [0.5, 0.6]})
    assert r"gen\_1\_x" in tables.latex_table2(tables.summarise(rows))
