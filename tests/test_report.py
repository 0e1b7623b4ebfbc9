"""The README's generated blocks: the stage-timings table built from recorded files."""
import json

from mapexrl import reports as report


def _write(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def test_timings_block_orders_stages_and_adds_recorded_training(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "REPO_ROOT", tmp_path)
    _write(tmp_path / "results/notebooks/timings.json", {
        "04_evaluate": {"seconds": 700.0, "disk_mb": 0.25, "reevaluate": True, "finished": "t4"},
        "00_maps": {"seconds": 4.4, "disk_mb": 1.0, "finished": "t0"}})
    # predictor: data generation + member training; SAC: summed invocations less the pauses
    _write(tmp_path / "weights/predictor/manifest.json", {"data_time_s": 250.0, "train_time_s": 2750.0})
    _write(tmp_path / "weights/policies/mapexrl/run.json", {"train_time_s": 10000.0, "paused_s": 1000.0})
    _write(tmp_path / "weights/policies/motion_primitive/run.json", {"train_time_s_last_session": 129.8})
    lines = report.timings_block().splitlines()
    rows = [r for r in lines[2:] if r.startswith("| ")]
    names = [r.split("|")[1].strip() for r in rows]
    assert names == ["00_maps", "01_train_predictor", "02_train_mapexrl",
                     "03_train_motion_primitive", "04_evaluate"]
    assert rows[1].endswith("| 50 min |") and "not run yet" in rows[1]
    assert rows[2].endswith("| 2.50 h |")
    assert rows[3].endswith("| 130 s |")
    assert "| 12 min |" in rows[4] and "re-evaluated" in rows[4] and rows[4].endswith("| — |")
    assert "`weights/` 0.0 MB" in lines[-1]


def test_timings_block_absent_without_timings(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "REPO_ROOT", tmp_path)
    assert report.timings_block() is None


def test_blocks_filled_in_readme_and_docs(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "REPO_ROOT", tmp_path)
    (tmp_path / "results" / "table2").mkdir(parents=True)
    (tmp_path / "results" / "table2" / "table2.md").write_text(
        "**title**\n\nReward (mean)\n\n| a |\n\nIoU (mean)\n\n| b |\n")
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("x\n<!-- table2-reward:start -->\nold\n<!-- table2-reward:end -->\n")
    (tmp_path / "docs" / "results.md").write_text("<!-- table2:start -->\n<!-- table2:end -->\n"
                                                  "<!-- bench:start -->\nkept\n<!-- bench:end -->\n")
    assert report.main() == 0
    readme = (tmp_path / "README.md").read_text()
    assert "Reward (mean)" in readme and "IoU" not in readme and "old" not in readme
    doc = (tmp_path / "docs" / "results.md").read_text()
    assert "IoU (mean)" in doc and "kept" in doc  # no benchmarks.json: its block is left alone
