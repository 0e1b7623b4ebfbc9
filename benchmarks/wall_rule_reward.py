"""The wall rule chosen on the *reward* of validation episodes (issue 14, session 22): the step
that ``docs/deviations.md`` ("Wall rule") names after the ridge rule's rerun, which showed that
the calibration's criterion (mean IoU over four coverage levels) does not see the reward's
IoU >= 0.95 stop.

The wall rule does not change a decision of the rule planners (their scores read the mean, not
the walls), only what the IoU counts, hence the reward and where the stop acts. So one episode per
(method, map, start), run with the stop switched off, gives every rule's episode exactly: at each
point where the simulator evaluates the IoU (every decision and the end) the recording metric
below scores the same mean under every rule, with the budget left there; a rule's episode ends
at its first point with IoU >= the stop (else at the real end), and its reward is the paper's
reward there (``mapexrl.simulator.paper_reward``).

Validation only: the nine KTH training maps, each predicted by its building-held-out twin
(``weights/predictor_held_out``, as ``mapexrl.prediction.calibrate``), three starts per map, the
rule planners whose decisions do not read the IoU. Never run on the test maps to choose anything.

    OMP_NUM_THREADS=1 python -m benchmarks.wall_rule_reward [--workers 2] [--out DIR]

Writes ``DIR/episodes/*.json`` (one per episode: a stopped run resumes), ``DIR/reward.csv`` and
``DIR/reward.md`` (default DIR: ``results/predictor/wall_rule_reward``) and prints the table.
"""
from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from mapexrl.artifacts import atomic_write_text
from mapexrl.config import NEVER, Config
from mapexrl.evaluation import episode_seed
from mapexrl.planners import RULES, run_episode
from mapexrl.planning_value import parse_maps
from mapexrl.simulator import Simulator, paper_reward
from mapexrl.starts import load_eval_starts

from .wall_rule_probe import rule

METHODS = ("mapex", "utility_greedy", "prediction_greedy", "nearest")
#: the rule in force (the committed manifests' ridge at 0.15), the reference of the paired columns
REFERENCE = "ridge 0.15"
DEFAULT_OUT = Path("results/predictor/wall_rule_reward")
DEFAULT_ROOT = Path("weights/predictor_held_out")
STARTS = 3


def rules() -> dict:
    """name -> (mean -> bool walls): plain cuts, ridges and their unions (walls where the mean
    is >= hi, or a ridge of the mean at >= lo; :func:`.wall_rule_probe.rule`)."""
    out = {f"plain {t:.2f}": rule("threshold", t) for t in (0.30, 0.35, 0.40, 0.50)}
    out.update({f"ridge {t:.2f}": rule("ridge", t) for t in (0.10, 0.15, 0.20)})
    out.update({f"union {lo:.2f} {hi:.2f}": rule("union", lo, hi)
                for lo in (0.10, 0.15) for hi in (0.35, 0.45, 0.55, 0.65, 0.75)})
    return out


class RecordingMetric:
    """Stands in for the simulator's metric: scores the mean under every rule of ``table`` and
    records (budget left, {rule: IoU}) at each call; returns the first rule's IoU (the episode
    runs with the stop switched off, so the value decides nothing)."""

    def __init__(self, base, sim: Simulator, table: dict):
        self.base, self.sim, self.table, self.points = base, sim, table, []

    def __call__(self, mean, observed) -> float:
        ious = {name: self.base(walls(mean), observed) for name, walls in self.table.items()}
        self.points.append((float(self.sim.remaining_budget), ious))
        return next(iter(ious.values()))


def rule_outcomes(points, stop: float, episode_cfg) -> dict:
    """rule -> (reward, IoU, budget left, index of the ending point) of the episode that stops at
    the rule's first point with IoU >= ``stop`` (else at the last point)."""
    out = {}
    for name in points[-1][1]:
        idx = next((i for i, (_, ious) in enumerate(points) if ious[name] >= stop), len(points) - 1)
        budget, ious = points[idx]
        out[name] = (paper_reward(ious[name], budget, episode_cfg), ious[name], budget, idx)
    return out


_CACHE: dict = {}


def rule_episode(m, predictor, planner, start, seed, table: dict, cfg: Config = Config()):
    """rule -> :func:`rule_outcomes` of one episode of ``planner`` (run once, the stop off);
    also the number of IoU points the run had."""
    sim = Simulator(m, predictor, replace(cfg, episode=replace(cfg.episode, iou_stop=NEVER)))
    rec = RecordingMetric(sim.metric, sim, table)
    sim.metric = rec
    run_episode(sim, planner, start, seed=seed)
    return rule_outcomes(rec.points, cfg.episode.iou_stop, cfg.episode), len(rec.points)


_CACHE: dict = {}


def job(method: str, map_id: str, start_index: int, root: str) -> list[dict]:
    import torch
    torch.set_num_threads(1)
    from mapexrl.prediction.calibrate import held_out_factory
    if "maps" not in _CACHE:
        _CACHE["maps"] = {m.map_id: m for m in parse_maps("train")}
        _CACHE["starts"] = load_eval_starts(list(_CACHE["maps"].values()), n=STARTS)
        _CACHE["factory"] = held_out_factory(Path(root))
    m = _CACHE["maps"][map_id]
    if map_id not in _CACHE:
        _CACHE[map_id] = _CACHE["factory"](m)
    cfg = Config()
    out, n_points = rule_episode(m, _CACHE[map_id], RULES[method](),
                                 _CACHE["starts"][map_id][start_index],
                                 episode_seed(cfg.evaluation.seed, map_id, start_index), rules(), cfg)
    return [{"method": method, "map": map_id, "start_index": start_index, "rule": name,
             "reward": r, "iou": iou, "budget_left": b, "points": idx + 1,
             "points_run": n_points}
            for name, (r, iou, b, idx) in out.items()]


def run(out: Path, root: Path, workers: int) -> pd.DataFrame:
    from tqdm import tqdm
    folder = out / "episodes"
    folder.mkdir(parents=True, exist_ok=True)
    maps_ = parse_maps("train")
    todo = [(me, m.map_id, i) for m in maps_ for i in range(STARTS) for me in METHODS]
    path = lambda t: folder / f"{t[0]}__{t[1]}__{t[2]}.json"
    pending = [t for t in todo if not path(t).exists()]
    with ProcessPoolExecutor(workers) as pool:
        futs = {pool.submit(job, *t, str(root)): t for t in pending}
        for f in tqdm(as_completed(futs), total=len(futs), desc="validation episodes"):
            atomic_write_text(path(futs[f]), json.dumps(f.result()))
    return pd.DataFrame([r for t in todo for r in json.loads(path(t).read_text())])


def tables(df: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(mean reward per rule x method, with the mean over methods; paired difference to the
    reference rule per rule: mean and 95 % t half-width over all episodes)."""
    from scipy import stats
    t = df.pivot_table(index="rule", columns="method", values="reward", aggfunc="mean")
    t["all"] = df.groupby("rule").reward.mean()
    key = ["method", "map", "start_index"]
    ref = df[df.rule == REFERENCE].set_index(key).reward
    rows = []
    for name, g in df.groupby("rule"):
        d = g.set_index(key).reward - ref
        n = len(d)
        hw = stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n) if n > 1 else np.nan
        rows.append({"rule": name, "paired_mean": d.mean(), "ci95": hw, "n": n,
                     "wins": int((d > 1e-9).sum()), "losses": int((d < -1e-9).sum())})
    return t.sort_values("all", ascending=False), pd.DataFrame(rows).set_index("rule")


def markdown(t: pd.DataFrame, p: pd.DataFrame, n_eps: int, command: str) -> str:
    cols = [c for c in t.columns if c != "all"]
    md = ["# Wall rule chosen on the reward of validation episodes", "",
          f"Mean paper reward of {n_eps} validation episodes per rule (the nine KTH training maps, "
          f"{STARTS} starts each, methods {', '.join(cols)}; each map predicted by its "
          "building-held-out twin), every rule scoring the same trajectories with its own "
          f"IoU >= 0.95 stop (`benchmarks/wall_rule_reward.py`). Paired: the rule minus "
          f"`{REFERENCE}` (the rule in force), mean and 95 % t half-width over the episodes.", "",
          f"Command: `{command}`", "",
          "| rule | " + " | ".join(cols) + " | all | paired vs ridge 0.15 | wins / losses |",
          "|---" * (len(cols) + 4) + "|"]
    for name, row in t.iterrows():
        q = p.loc[name]
        md.append(f"| {name} | " + " | ".join(f"{row[c]:.1f}" for c in cols) +
                  f" | {row['all']:.1f} | {q.paired_mean:+.1f} ± {q.ci95:.1f} | "
                  f"{q.wins} / {q.losses} |")
    return "\n".join(md) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="python -m benchmarks.wall_rule_reward",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--held-out", type=Path, default=DEFAULT_ROOT,
                    help="folder of the building-held-out twins")
    a = ap.parse_args(argv)
    if a.workers < 1:
        ap.error(f"--workers {a.workers}: expected at least 1")
    df = run(a.out, a.held_out, a.workers)
    t, p = tables(df)
    df.to_csv(a.out / "reward.csv", index=False)
    command = "OMP_NUM_THREADS=1 python -m benchmarks.wall_rule_reward " + " ".join(argv)
    n_eps = int(df[df.rule == REFERENCE].shape[0])
    atomic_write_text(a.out / "reward.md", markdown(t, p, n_eps, command.strip()))
    print(t.round(1).to_string())
    print(p.round(2).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
