"""Leakage check: the main ensemble versus an ensemble that never saw a floor of the building.

``python -m mapexrl.prediction.held_out --building 50052748 [--train]`` scores both on the test
maps of that building (the quality protocol of :mod:`.quality`) and writes
``results/predictor/held_out_<building>.{csv,md}`` with the command beside them. ``--train``
first trains (or resumes) the held-out ensemble into ``weights/predictor_held_out/<building>``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..config import REPO_ROOT
from ..maps import building_of
from ..sources import maps_for
from ..tables import df_to_markdown
from .ensemble import DEFAULT_WEIGHTS, EnsemblePredictor, train_ensemble
from .quality import evaluate_quality, quality_table, test_snapshots

HELD_OUT_ROOT = REPO_ROOT / "weights" / "predictor_held_out"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.prediction.held_out", description=__doc__)
    ap.add_argument("--building", required=True, help="building id (see mapexrl/data/splits.json)")
    ap.add_argument("--train", action="store_true", help="train/resume the held-out ensemble first")
    ap.add_argument("--starts", type=int, default=3, help="fixed starts per test map")
    args = ap.parse_args(argv)
    weights = HELD_OUT_ROOT / args.building
    if args.train:
        train_ensemble(weights, profile="paper", seed=0, held_out_building=args.building)
    from ..evaluation import load_eval_starts
    test = [m for m in maps_for("test").maps if building_of(m.map_id) == args.building]
    if not test:
        print(f"error: no test map in building {args.building}", file=sys.stderr)
        return 2
    t = time.perf_counter()
    snaps = test_snapshots(test, load_eval_starts(test), n_starts=args.starts)
    q = evaluate_quality(test, snaps, {"ensemble": EnsemblePredictor(DEFAULT_WEIGHTS),
                                       "ensemble_held_out": EnsemblePredictor(weights)})
    out = REPO_ROOT / "results" / "predictor"
    out.mkdir(parents=True, exist_ok=True)
    q.to_csv(out / f"held_out_{args.building}.csv", index=False)
    table = quality_table(q)
    (out / f"held_out_{args.building}.md").write_text(
        f"Test maps {', '.join(m.paper_name or m.map_id for m in test)} (building {args.building}), "
        f"{len(snaps)} snapshots\n\n" + df_to_markdown(table) + "\n")
    (out / f"held_out_{args.building}.command.txt").write_text(
        "python -m mapexrl.prediction.held_out " + " ".join(argv if argv is not None else sys.argv[1:])
        + f"\nwall time {time.perf_counter() - t:.1f} s\n")
    from .figures import quality_curves
    quality_curves(q, REPO_ROOT / "figures" / f"predictor_held_out_{args.building}.png")
    print(df_to_markdown(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
