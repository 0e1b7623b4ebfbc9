"""Run every benchmark: ``python -m benchmarks [--only NAME ...] [--quick]``.

Prints each figure as ``name: value unit`` and merges them into results/benchmarks.json
(``{"name": {"value", "unit", "target"}}``); the command, machine and date of the run go to
results/benchmarks.meta.json.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from mapexrl.config import REPO_ROOT

from . import (core, evaluation, planning_value, policies, predictor, predictor_ffc, recorded,
               simulator)

SUITES = {"core": core.run, "simulator": simulator.run, "evaluation": evaluation.run,
          "predictor": predictor.run, "predictor_held_out": predictor.run_held_out,
          "predictor_ffc": predictor_ffc.run,
          "policies": policies.run, "recorded": recorded.run,
          "planning_value": planning_value.run, "planning_value_held_out": planning_value.run_held_out,
          "predictor_ffc_quality": predictor_ffc.run_quality,
          "predictor_ffc_held_out": predictor_ffc.run_held_out,
          "planning_value_ffc": planning_value.run_ffc,
          "planning_value_ffc_held_out": planning_value.run_ffc_held_out,
          "predictor_unweighted": predictor.run_unweighted,
          "planning_value_unweighted": planning_value.run_unweighted,
          "predictor_unweighted_held_out": predictor.run_unweighted_held_out,
          "planning_value_unweighted_held_out": planning_value.run_unweighted_held_out}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", choices=sorted(SUITES), help="suites to run (default all)")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions, skip slow references")
    ap.add_argument("--out", default=str(REPO_ROOT / "results" / "benchmarks.json"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    results = json.loads(out.read_text()) if out.exists() else {}
    for name in args.only or sorted(SUITES):
        for key, fig in SUITES[name](quick=args.quick).items():
            print(f"{key}: {fig['value']:.4g} {fig['unit']}"
                  + (f"  (target {fig['target']})" if fig.get("target") else ""), flush=True)
            results[key] = fig
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    meta_path = out.with_suffix(".meta.json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT,
                                capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = ""
    meta.update({s: {"command": "python -m benchmarks " + " ".join(argv or sys.argv[1:]),
                     "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "code_version": commit,
                     "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                                f"Python {platform.python_version()}"}
                 for s in (args.only or sorted(SUITES))})
    meta_path.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
