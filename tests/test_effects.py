"""Paired effects between two evaluation folders (mapexrl.effects), on a tiny map written to disk."""
import json

import numpy as np
import pytest

from mapexrl import effects


def _folder(root, name, rewards, trajectories):
    folder = root / name / "episodes"
    folder.mkdir(parents=True)
    for i, (reward, traj) in enumerate(zip(rewards, trajectories)):
        for method in ("nearest", "tools.diagnostic_planners:UtilityGreedy"):
            row = {"method": method, "map": "tiny", "start_index": i, "reward": reward, "seed": i}
            key = f"{method.replace('.', '-').replace(':', '-')}__tiny__{i:02d}"
            np.savez_compressed(folder / f"{key}.npz", trajectory=np.asarray(traj, np.int16),
                                iou_curve=np.zeros((0, 3)), goals=np.zeros((0, 3), np.int32))
            (folder / f"{key}.json").write_text(json.dumps(row))
    return root / name


def _tiny_map(root):
    """Raw MapEx arrays at 0.05 m under ``root/maps/tiny``: a room with an opening in its
    bottom wall, free space outside; returns the maps folder."""
    occ = np.full((60, 80), 254, np.uint8)
    occ[[10, 40], 10:70] = 0
    occ[10:41, [10, 69]] = 0
    occ[40, 30:40] = 254
    valid = np.zeros_like(occ)
    valid[11:40, 11:69] = 1
    (root / "maps" / "tiny").mkdir(parents=True)
    np.save(root / "maps" / "tiny" / "occ_map.npy", occ)
    np.save(root / "maps" / "tiny" / "valid_space.npy", valid)
    return root / "maps"


def test_paired_effects_and_leaving_the_building(tmp_path):
    _tiny_map(tmp_path)
    inside, outside = [(10, 20), (12, 20)], [(10, 20), (27, 17)]  # 0.1 m cells; row 27 is outside
    before = _folder(tmp_path, "before", [100.0, 200.0, 300.0], [outside, inside, inside])
    after = _folder(tmp_path, "after", [110.0, 230.0, 300.0], [inside, inside, inside])
    t = effects.paired(before, after, data_dir=tmp_path / "maps")
    assert set(t["method"]) == {"nearest", "utility_greedy"}
    row = t[(t["method"] == "nearest") & (t["map"] == "Combined")].iloc[0]
    assert row["reward before"] == pytest.approx(200) and row["reward after"] == pytest.approx(640 / 3)
    assert row["paired difference"] == pytest.approx(40 / 3) and row["n"] == 3
    assert (row["left building before"], row["left building after"]) == (1, 0)
    assert row["seeds differ"] == 0 and row["before from"] == "before"
    # where two "before" folders hold an episode, the first one's is taken
    extra = _folder(tmp_path, "extra", [0.0, 0.0, 0.0, 400.0], [inside] * 4)
    t = effects.paired([before, extra], after, data_dir=tmp_path / "maps")
    row = t[(t["method"] == "nearest") & (t["map"] == "Combined")].iloc[0]
    assert row["reward before"] == pytest.approx(200) and row["before from"] == "before"
    assert effects.short_method("tools.diagnostic_planners:PredictionGreedy") == "prediction_greedy"
    assert effects.short_method("mapex") == "mapex"


def test_paired_effect_writes_the_paired_table_and_refuses_a_folder_without_episodes(tmp_path):
    from benchmarks import paired_effect

    _tiny_map(tmp_path)
    inside = [(10, 20), (12, 20)]
    before = _folder(tmp_path, "before", [100.0, 200.0], [inside, inside])
    after = _folder(tmp_path, "after", [150.0, 150.0], [inside, inside])
    (after / "command.txt").write_text("python -m mapexrl evaluate --methods nearest")
    out = tmp_path / "retrain.md"
    assert paired_effect.main([str(before), str(after), "--out", str(out),
                                "--data", str(tmp_path / "maps")]) == 0
    text = out.read_text()
    assert "| nearest | Combined | 150.0 | 150.0 | 0.0 |" in text
    assert "python -m mapexrl evaluate --methods nearest" in text and "(no command.txt)" in text
    with pytest.raises(SystemExit, match="no episodes/ folder"):
        paired_effect.main([str(tmp_path / "maps"), str(after)])


def test_paired_effect_names_the_stage_records_and_the_source_of_a_folder(tmp_path):
    from benchmarks import paired_effect

    results = tmp_path / "results"
    episodes = results / "evaluation" / "ensemble"
    (episodes / "episodes").mkdir(parents=True)
    (episodes / "command.txt").write_text("python -m mapexrl evaluate --methods nearest")
    (results / "table2").mkdir()
    record = f"notebook 04; episodes in {paired_effect._rel(episodes)} (config.json there)"
    (results / "table2" / "command.txt").write_text(record)
    (results / "other").mkdir()
    (results / "other" / "command.txt").write_text("episodes in results/evaluation/elsewhere ")
    text = paired_effect._command(episodes, results)
    assert "--methods nearest" in text and record in text and "elsewhere" not in text
    (episodes / "source.txt").write_text("copied before the retraining")
    assert paired_effect._command(episodes, results).endswith("copied before the retraining")


def test_generated_paired_counts_identical_episodes_and_names_a_missing_folder(tmp_path):
    import pandas as pd

    from benchmarks import generated_paired

    rows = [{"method": meth, "map": f"gen_{p}", "start_index": s, "reward": r}
            for meth, rewards in (("mapexrl_plus", [10.0, 20.0, 30.0, 40.0]),
                                  ("utility_greedy", [10.0, 20.0, 30.0, 36.0]))
            for (p, s), r in zip([(0, 0), (0, 1), (1, 0), (1, 1)], rewards)]
    pd.DataFrame(rows).to_csv(tmp_path / "episodes.csv", index=False)
    assert generated_paired.main([str(tmp_path)]) == 0
    text = (tmp_path / "paired.md").read_text()
    # mean difference 1.0 over 4 episodes, 3 of them identical
    assert "| mapexrl_plus − utility_greedy | 1.0 |" in text and text.split("\n")[6].endswith("| 3 |")
    with pytest.raises(SystemExit, match="no episodes.csv"):
        generated_paired.main([str(tmp_path / "nowhere")])


def test_an_after_side_of_today_is_labelled(tmp_path, monkeypatch):
    maps = _tiny_map(tmp_path)
    inside = [(10, 20), (12, 20)]
    _folder(tmp_path / "results", "before", [100.0, 200.0], [inside, inside])
    _folder(tmp_path / "results" / "evaluation", "ensemble", [110.0, 190.0], [inside, inside])
    _folder(tmp_path / "results", "frozen", [110.0, 190.0], [inside, inside])
    monkeypatch.setattr(effects, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(effects, "EFFECTS_DIR", tmp_path / "results")
    monkeypatch.setattr(effects, "EFFECTS", [("Moving", ["before"], [effects.TODAY], "a -> b"),
                                             ("Frozen", ["before"], ["frozen"], "a -> c")])
    assert effects.main(["--data", str(maps)]) == 0
    text = (tmp_path / "results" / "README.md").read_text()
    assert "before -> evaluation/ensemble (today's Table II): a -> b." in text
    assert "before -> frozen: a -> c." in text
