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


def test_predictor_name_is_recorded_from_the_predictor():
    m, start = corridor_map()
    s = us.StudySession(m, ObservedOnlyPredictor(), start)
    assert s.record()["predictor"] == "observed"
    assert _session(predictor_name="given").record()["predictor"] == "given"


def test_readme_snippet_sessions_are_counted_with_the_paper_predictor(tmp_path):
    """The README snippet passes no predictor name: the ensemble names itself as the paper
    profile's Table I expects; an ensemble of another folder is named after that folder."""
    from mapexrl.pipeline import stage_paths
    from mapexrl.prediction.ensemble import DEFAULT_WEIGHTS
    from mapexrl.registry import ensemble, make_predictor
    m, start = corridor_map()
    assert make_predictor("ensemble", m).name == stage_paths("paper", kth=True).predictor == "ensemble"
    import shutil
    other = shutil.copytree(DEFAULT_WEIGHTS, tmp_path / "other_weights")
    assert ensemble(other).name == f"ensemble:{other.resolve()}"
    rec = {"done": True, "stopped": False, "end_reason": "budget", "round": 1, "map": m.map_id,
           "map_label": "Map 1", "start": list(start), "budget": 500,
           "predictor": make_predictor("ensemble", m).name}
    filt = us.Table1Filter({m.map_id: "Map 1"}, stage_paths("paper", kth=True).predictor,
                           {"rounds_1_2": {m.map_id: [list(start)]}, "round_3": {}}, 500)
    assert filt.why_not(rec) is None
    assert "another predictor" in filt.why_not({**rec, "predictor": "EnsemblePredictor"})
    assert "start" in filt.why_not({**rec, "round": 3})
    assert filt.why_not({**rec, "stopped": True}) == "stopped by the person"


# --- the screen --------------------------------------------------------------------------------
def test_layout_fits_the_screen_side_by_side_or_stacked():
    from mapexrl import study_view as view
    for shape in ((326, 428), (211, 1354), (301, 1029), (60, 600), (900, 300)):
        lay = view.fit_layout(shape)
        w = 2 * lay.width + view.GAP if lay.side_by_side else lay.width
        h = lay.height if lay.side_by_side else 2 * lay.height + view.GAP + 24
        assert w <= view.SCREEN[0] - view.CHROME[0] + 1
        assert h <= view.SCREEN[1] - view.CHROME[1] - view.APP_ROWS_H + 1
        assert abs(lay.width / lay.height - shape[1] / shape[0]) < 0.05 * shape[1] / shape[0]
    assert view.fit_layout((326, 428)).side_by_side  # Map 1: side by side
    assert not view.fit_layout((211, 1354)).side_by_side  # Map 2, long: stacked


def test_labels_do_not_collide_and_stay_inside(rng):
    from mapexrl import study_view as view
    w, h = 500, 300
    pts = np.stack([rng.uniform(20, w - 20, 25), rng.uniform(20, h - 20, 25)], axis=1)
    sizes = [view.badge_size(str(k + 1)) for k in range(len(pts))]
    boxes = view.place_labels(pts, sizes, w, h)
    assert all(0 <= b[0] and 0 <= b[1] and b[2] <= w and b[3] <= h for b in boxes)
    markers = [(x - view.DOT_R, y - view.DOT_R, x + view.DOT_R, y + view.DOT_R) for x, y in pts]
    for i, a in enumerate(boxes):
        for j, b in enumerate(boxes):
            if i < j:
                assert view._overlap(a, b) == 0, (i, j)
            if i != j:
                assert view._overlap(a, markers[j]) == 0, (i, j)
    # walls: a badge beside a vertical wall goes to the free side
    walls = np.zeros((h, w), bool)
    walls[:, 260:] = True
    (box,) = view.place_labels(np.array([[250.0, 150.0]]), [view.badge_size("1")], w, h, walls)
    assert box[2] <= 260


def test_map_panel_numbers_frontiers_readably():
    from mapexrl import study_view as view
    s = _session()
    lay = view.fit_layout(s.map.shape)
    html = view.map_html(view.observed_rgb(s.observed), lay, trajectory=s.sim.log.trajectory,
                         frontiers=s.frontiers, id_prefix="mxtest-0")
    assert view.LABEL_PX >= 12 and f'font-size="{view.LABEL_PX}px"' in html
    for k in range(len(s.frontiers)):
        assert f'id="mxtest-0-{k}-dot"' in html and f">{k + 1}</text>" in html
    assert html.count("data:image/png;base64,") == 1 and "mx-robot" in html and "mx-start" in html


def _app(tmp_path, **kw):
    pytest.importorskip("ipyevents")
    return us.StudyApp(_session(), sessions_dir=tmp_path, warm=False, **kw)


def test_study_app_plays_by_map_clicks_to_the_end_screen(tmp_path):
    app = _app(tmp_path)
    s = app.session
    assert len(app.buttons.children) == len(s.frontiers) > 0
    assert "data-state='ready'" in app.status.value and "IoU × 1000 + budget left" in app.status.value
    assert f'id="{app.uid}-0-0-dot"' in app.observed_map.value
    seen = []
    app.status.observe(lambda ch: seen.append(ch["new"]), "value")
    app._on_click({"target": {"id": f"{app.uid}-0-0-num"}})  # a click on frontier 1's number
    assert len(s.choices) == 1 and "Reached frontier 1" in app.message.value
    assert any("data-state='busy'" in v and "Driving to frontier 1" in v for v in seen)
    app._on_click({"target": {"id": f"{app.uid}-0-0-dot"}})  # stale: shown for decision 0
    assert len(s.choices) == 1
    app._on_click({"target": {"id": ""}})  # beside the frontiers: a hint, no move
    assert len(s.choices) == 1 and "Click on an orange frontier" in app.message.value
    n = 1
    while not s.done:
        app._on_click({"target": {"id": f"{app.uid}-{n}-0-dot"}})
        n += 1
        assert n < 200
    assert "data-state='over'" in app.status.value and "Episode over" in app.status.value
    assert "Final reward" in app.status.value and "episode_ended" not in app.message.value
    assert app.stop.disabled and all(b.disabled for b in app.buttons.children)
    assert "data-frontier" not in app.observed_map.value  # nothing left to click
    # the paper profile's Table I counts the ensemble's sessions only
    assert "It is not counted in Table I: played with another predictor" in app.message.value
    assert len(list(tmp_path.glob("*.json"))) == 1 and len(app.timings) == n


def test_study_app_stop_asks_first_and_is_not_counted(tmp_path):
    app = _app(tmp_path)
    app.buttons.children[0].click()  # the number buttons: the keyboard-friendly fallback
    assert len(app.session.choices) == 1
    app.stop.click()
    assert app.confirm.layout.display == "flex" and not app.session.done
    app.confirm_no.click()
    assert app.confirm.layout.display == "none" and not app.session.done
    app.stop.click()
    app.confirm_yes.click()
    assert app.session.done and app.session.stopped and list(tmp_path.glob("*.json"))
    assert "you stopped it" in app.status.value and "does not count" in app.status.value
    assert app.stop.disabled


def test_study_app_says_a_protocol_session_counts(tmp_path):
    m, _ = corridor_map()
    filt = us.Table1Filter({m.map_id: "Map 1"}, "observed", None, None)
    app = _app(tmp_path, table1=filt)
    while not app.session.done:
        app.choose(0, len(app.session.choices))
    assert "It counts in Table I (row Human (ours) R1, Map 1)" in app.message.value
    assert len(us.load_sessions(tmp_path, table1=filt)) == 1


def test_warm_up_leaves_the_session_as_it_was():
    s = _session()
    before = (s.observed.copy(), s.remaining_budget, list(s.sim.log.trajectory))
    assert us.warm_up(s) > 0
    assert np.array_equal(s.observed, before[0]) and s.remaining_budget == before[1]
    assert s.sim.log.trajectory == before[2] and not s.choices


def test_notebook_05_is_paired_with_its_py_percent_source():
    """notebooks/05_user_study.py (jupytext py:percent) is the source; the .ipynb must match."""
    jupytext = pytest.importorskip("jupytext")
    from mapexrl.config import REPO_ROOT
    nb_dir = REPO_ROOT / "notebooks"
    assert (nb_dir / "jupytext.toml").read_text().strip() == 'formats = "ipynb,py:percent"'
    src = jupytext.read(nb_dir / "05_user_study.py")
    have = jupytext.read(nb_dir / "05_user_study.ipynb")
    assert [(c.cell_type, c.source) for c in src.cells] == [(c.cell_type, c.source) for c in have.cells]
    assert src.cells[1].metadata.get("tags") == ["parameters"]
    assert not (nb_dir / "src" / "make_05.py").exists()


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
