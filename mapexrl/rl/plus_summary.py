"""The validation log of MapExRL+ / No-Pred+ runs as a Markdown table.

    python -m mapexrl.rl.plus_summary RUN_DIR [RUN_DIR ...] [--out FILE] [--figure PNG]

Each RUN_DIR is an ``--out`` folder of ``python -m mapexrl.rl.plus`` (its ``run.json``). Per
validation it lists the mean paper reward on the validation plans, its difference from the
best-utility rule on the same starts, and the critic diagnostics of
:func:`mapexrl.rl.plus.validate`. ``--figure`` draws the training curves: the paper reward of the
training episodes (running mean) and of the validations, with the rule's validation reward.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

COLUMNS = [("decisions", "decisions", "{:d}"), ("mean_reward", "reward", "{:.1f}"),
           ("minus_rule", "− rule", "{:+.1f}"), ("minus_rule_ci95", "± (95 %, paired)", "{:.1f}"),
           ("critic_actor_agreement", "critic best = actor", "{:.2f}"),
           ("rule_agreement", "actor = rule", "{:.2f}"),
           ("q_utility_spearman", "Spearman(Q, utility)", "{:.2f}"),
           ("q_sensitivity_hard", "ΔQ chosen slot", "{:.3f}"),
           ("q_sensitivity_soft", "ΔQ relaxation", "{:.3f}"), ("q_spread", "Q spread", "{:.3f}")]


def run_table(run_dir: Path) -> str:
    run = json.loads((run_dir / "run.json").read_text())
    cfg = run["config"]
    teacher = cfg.get("teacher", "utility")
    rule = "rule" if teacher == "utility" else f"teacher ({teacher}; the '− rule' column is minus it)"
    head = (f"### {run_dir.name}: {run['variant']}, {cfg['algorithm']}, predictor "
            f"{cfg['predictor']}{', lookahead features' if cfg.get('lookahead') else ''}\n\n"
            f"{run.get('decisions', '?')} decisions, "
            f"{run.get('train_time_s', '?')} s wall, {run.get('invocations', '?')} invocation(s); "
            f"{rule} on the validation starts: {run.get('rule_validation_reward', float('nan')):.1f}; "
            f"exported: {run.get('exported', 'not yet')}. Q values in shaped-reward units "
            f"(reward_scale {cfg['reward_scale']} x paper points)\n")
    lines = ["| " + " | ".join(c[1] for c in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    for v in run.get("validations", []):
        # runs logged before a column existed show a dash there
        lines.append("| " + " | ".join(fmt.format(v[k]) if k in v else "–"
                                       for k, _, fmt in COLUMNS) + " |")
    return head + "\n" + "\n".join(lines) + "\n"


def _log_rows(run_dir: Path) -> list[dict]:
    path = run_dir / "train_log.jsonl"
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def training_figure(runs: list[Path], path: Path, window: int = 25) -> Path:
    """Per run: the training episodes' paper reward (running mean over ``window`` episodes,
    the seeding phase greyed) and the validation reward against the rule's."""
    import matplotlib.pyplot as plt
    import numpy as np

    from ..viz import save

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for i, run_dir in enumerate(runs):
        run = json.loads((run_dir / "run.json").read_text())
        rows = _log_rows(run_dir)
        eps = [r for r in rows if r.get("event") == "episode"]
        colour = f"C{i}"
        name = run_dir.name  # the run's folder (a variant may have several runs)
        teacher = run["config"].get("teacher", "utility")
        ref = "rule" if teacher == "utility" else f"teacher ({teacher})"
        if eps:
            x = np.array([r["decisions"] for r in eps])
            y = np.array([r["reward"] for r in eps], float)
            k = min(window, len(y))
            smooth = np.convolve(y, np.ones(k) / k, mode="valid")
            axes[0].plot(x[k - 1:], smooth, color=colour, label=name)
            seed_end = max((r["decisions"] for r in eps if r.get("phase") == "seed"), default=0)
            axes[0].axvspan(0, seed_end, color="0.9", zorder=0)
        vals = [r for r in rows if r.get("event") == "validation"]
        if vals:
            axes[1].plot([v["decisions"] for v in vals], [v["mean_reward"] for v in vals], "o-",
                         color=colour, label=name)
            best = max(vals, key=lambda v: v["mean_reward"])
            axes[1].plot(best["decisions"], best["mean_reward"], "*", ms=14, color=colour,
                         label=f"{name}: exported (best)")
        rule = run.get("rule_validation_reward")
        if rule is not None:
            axes[1].axhline(rule, color=colour, ls="--", lw=0.9, label=f"{ref} on {name}'s starts")
    axes[0].set(xlabel="decisions", ylabel=f"paper reward (running mean of {window} episodes)",
                title="training episodes (grey: seeding by the rule or teacher)")
    axes[1].set(xlabel="decisions", ylabel="mean paper reward",
                title="validation (generated plans, never trained on)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--figure", type=Path, help="PNG of the training and validation curves")
    args = ap.parse_args(argv)
    missing = [str(r) for r in args.runs if not (r / "run.json").exists()]
    if missing:
        print(f"error: no run.json in {', '.join(missing)}", file=sys.stderr)
        return 2
    text = "\n".join(run_table(r) for r in args.runs)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    if args.figure:
        print(f"wrote {training_figure(args.runs, args.figure)}")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
