"""The probe behind the next choice of the wall rule (issue 14, session 21): the validation IoU
of several wall rules on the calibration protocol of ``mapexrl.prediction.calibrate`` (the KTH
training maps, each predicted by its building-held-out twin; snapshots at 20 / 40 / 60 / 80 %
and also 90 % coverage, near where the reward's IoU >= 0.95 stop acts), including the *union*
rule that the library does not have yet: walls where the mean is >= ``hi``, or a ridge of the
mean at >= ``lo`` (``mapexrl.walls``).

    OMP_NUM_THREADS=1 python -m benchmarks.wall_rule_probe [HELD_OUT_ROOT]

HELD_OUT_ROOT defaults to ``weights/predictor_held_out`` (the compact twins). Prints mean IoU per
rule and level and the mean over the levels. Never run on the test maps to choose anything."""
from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from mapexrl.metrics import IoUMetric
from mapexrl.planning_value import parse_maps
from mapexrl.prediction.calibrate import held_out_factory
from mapexrl.prediction.quality import LEVELS, test_snapshots
from mapexrl.starts import load_eval_starts
from mapexrl.walls import predicted_walls

PROBE_LEVELS = tuple(LEVELS) + (0.9,)


def rule(kind: str, threshold: float, hi: float | None = None):
    """mean -> bool walls: ``kind`` "threshold" or "ridge" of :func:`predicted_walls` at
    ``threshold``, or "union": the ridge at ``threshold`` or the mean >= ``hi``."""
    if kind == "union":
        return lambda mu: predicted_walls(mu, threshold, "ridge") | (mu >= hi)
    return lambda mu: predicted_walls(mu, threshold, kind)


def rules() -> dict:
    """name -> (mean -> bool walls): the plain cut and the ridge as committed, and the unions."""
    out = {"plain 0.35": rule("threshold", 0.35), "ridge 0.15": rule("ridge", 0.15)}
    for lo in (0.10, 0.15, 0.20):
        for hi in (0.35, 0.45, 0.55, 0.65, 0.75):
            out[f"union lo {lo} hi {hi}"] = rule("union", lo, hi)
    return out


def probe(root: Path) -> pd.DataFrame:
    maps_ = parse_maps("train")
    factory = held_out_factory(root)
    snaps = test_snapshots(maps_, load_eval_starts(maps_, n=3), n_starts=3, levels=PROBE_LEVELS,
                           progress=True)
    by_id = {m.map_id: m for m in maps_}
    table, cache, rows = rules(), {}, []
    for s in snaps:
        m = by_id[s["map"]]
        if m.map_id not in cache:
            cache[m.map_id] = (IoUMetric(m.ground_truth, m.valid_space), factory(m))
        metric, predictor = cache[m.map_id]
        mean, _ = predictor.predict(s["observed"])
        for name, walls in table.items():
            rows.append({"rule": name, "level": s["level"], "iou": metric(walls(mean), s["observed"])})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    root = Path(argv[0]) if argv else Path("weights/predictor_held_out")
    df = probe(root)
    t = df.pivot_table(index="rule", columns="level", values="iou", aggfunc="mean")
    t["mean"] = t.mean(axis=1)
    print(t.sort_values("mean", ascending=False).round(4).to_string())
    print("snapshots per level:", df[df.rule == "plain 0.35"].groupby("level").size().to_dict())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
