"""benchmarks.paired_calibration: the paired difference of two calibrate runs."""
import pandas as pd
import pytest

from benchmarks.paired_calibration import main, paired


def _run(ious, thresholds=(0.25, 0.5)):
    rows = [{"map": m, "snapshot": s, "level": lv, "threshold": t, "iou": iou + (t == 0.5)}
            for (m, s, lv), iou in ious.items() for t in thresholds]
    return pd.DataFrame(rows)


BASE = {("a", 0, 0.2): 0.40, ("a", 1, 0.4): 0.60, ("b", 0, 0.2): 0.50}
NEW = {("a", 0, 0.2): 0.45, ("a", 1, 0.4): 0.58, ("b", 0, 0.2): 0.53}


def test_paired_difference_at_the_threshold():
    m = paired(_run(BASE), _run(NEW), 0.25)
    assert len(m) == 3
    assert m.d.sum() == pytest.approx(0.05 - 0.02 + 0.03)
    assert m.set_index("map").loc["b", "d"] == pytest.approx(0.03)


def test_mismatched_snapshots_and_bad_columns_are_named(tmp_path):
    with pytest.raises(SystemExit, match="same snapshots"):
        paired(_run(BASE), _run({**NEW, ("c", 0, 0.2): 0.1}), 0.25)
    with pytest.raises(SystemExit, match="NEW: not a calibrate CSV"):
        paired(_run(BASE), _run(NEW).drop(columns="iou"), 0.25)
    with pytest.raises(SystemExit, match="no snapshot in common"):
        paired(_run(BASE), _run(NEW), 0.3)


def test_main_prints_the_table(tmp_path, capsys):
    _run(BASE).to_csv(tmp_path / "base.csv", index=False)
    _run(NEW).to_csv(tmp_path / "new.csv", index=False)
    main([str(tmp_path / "base.csv"), str(tmp_path / "new.csv")])
    out = capsys.readouterr().out
    assert "3 snapshots" in out and "| all | 0.500 | 0.520 | +0.0200" in out
