"""The validation log of MapExRL+ / No-Pred+ runs as a Markdown table.

    python -m mapexrl.rl.plus_summary RUN_DIR [RUN_DIR ...] [--out FILE]

Each RUN_DIR is an ``--out`` folder of ``python -m mapexrl.rl.plus`` (its ``run.json``). Per
validation it lists the mean paper reward on the validation plans, its difference from the
best-utility rule on the same starts, and the critic diagnostics of
:func:`mapexrl.rl.plus.validate`.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

COLUMNS = [("decisions", "decisions", "{:d}"), ("mean_reward", "reward", "{:.1f}"),
           ("minus_rule", "− rule", "{:+.1f}"),
           ("critic_actor_agreement", "critic best = actor", "{:.2f}"),
           ("rule_agreement", "actor = rule", "{:.2f}"),
           ("q_utility_spearman", "Spearman(Q, utility)", "{:.2f}"),
           ("q_sensitivity_hard", "ΔQ chosen slot", "{:.3f}"),
           ("q_sensitivity_soft", "ΔQ relaxation", "{:.3f}"), ("q_spread", "Q spread", "{:.3f}")]


def run_table(run_dir: Path) -> str:
    run = json.loads((run_dir / "run.json").read_text())
    cfg = run["config"]
    head = (f"### {run_dir.name}: {run['variant']}, {cfg['algorithm']}, predictor "
            f"{cfg['predictor']}\n\n{run.get('decisions', '?')} decisions, "
            f"{run.get('train_time_s', '?')} s wall, {run.get('invocations', '?')} invocation(s); "
            f"rule on the validation starts: {run.get('rule_validation_reward', float('nan')):.1f}; "
            f"exported: {run.get('exported', 'not yet')}. Q values in shaped-reward units "
            f"(reward_scale {cfg['reward_scale']} x paper points)\n")
    lines = ["| " + " | ".join(c[1] for c in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    for v in run.get("validations", []):
        lines.append("| " + " | ".join(fmt.format(v[k]) for k, _, fmt in COLUMNS) + " |")
    return head + "\n" + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    missing = [str(r) for r in args.runs if not (r / "run.json").exists()]
    if missing:
        print(f"error: no run.json in {', '.join(missing)}", file=sys.stderr)
        return 2
    text = "\n".join(run_table(r) for r in args.runs)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
