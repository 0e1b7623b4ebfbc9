"""Paired comparison of two validation runs of ``mapexrl.prediction.calibrate`` on the same
snapshots (for example two fine-tuning recipes of the building-held-out twins):

    python -m benchmarks.paired_calibration BASE.csv NEW.csv [THRESHOLD]

Both CSVs are ``wall_threshold.csv`` files (columns map, snapshot, level, threshold, iou) made on
one thread count (predictions differ in the last bits across thread counts). Printed, at the
threshold (default 0.25): the mean IoU of each and the paired difference NEW - BASE with its
bootstrap 95 % CI, per coverage level and over all snapshots, then the mean difference per map."""
import sys

import numpy as np
import pandas as pd

from mapexrl.planning_value import paired_bootstrap_ci

KEYS = ["map", "snapshot", "level", "threshold"]


def paired(base: pd.DataFrame, new: pd.DataFrame, threshold: float) -> pd.DataFrame:
    """The snapshots of both runs at ``threshold``, joined: columns ``base``, ``new``, ``d``."""
    for name, df in (("BASE", base), ("NEW", new)):
        missing = set(KEYS + ["iou"]) - set(df.columns)
        if missing:
            raise SystemExit(f"{name}: not a calibrate CSV (missing columns {sorted(missing)})")
    base, new = (df[np.isclose(df.threshold, threshold)] for df in (base, new))
    m = base.merge(new, on=KEYS, suffixes=("_base", "_new"))
    if m.empty:
        raise SystemExit(f"no snapshot in common at threshold {threshold}")
    if not len(m) == len(base) == len(new):
        raise SystemExit("the two runs do not hold the same snapshots")
    return m.assign(base=m.iou_base, new=m.iou_new, d=m.iou_new - m.iou_base)


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) not in (2, 3):
        raise SystemExit(__doc__)
    threshold = float(argv[2]) if len(argv) == 3 else 0.25
    m = paired(pd.read_csv(argv[0]), pd.read_csv(argv[1]), threshold)
    print(f"threshold {threshold}: {len(m)} snapshots")
    print("| level | base | new | new - base (95 % CI) | snapshots |\n|---|---|---|---|---|")
    for level, g in [*m.groupby("level"), ("all", m)]:
        lo, hi = paired_bootstrap_ci(g.new.values, g.base.values)
        print(f"| {level} | {g.base.mean():.3f} | {g.new.mean():.3f} | "
              f"{g.d.mean():+.4f} ({lo:+.4f}, {hi:+.4f}) | {len(g)} |")
    print("\nmean difference per map:")
    print(m.groupby("map").d.mean().round(4).to_string())


if __name__ == "__main__":
    main()
