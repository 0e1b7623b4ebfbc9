"""Lookahead on an imagined floor plan: does a short rollout on the *predicted* map rank frontiers
the way the exact rollouts of MapExRL+ (rollout) do? A probe for issues 14 and 15.

The rollout learner (:mod:`mapexrl.rl.plus_rollout`) measured, on the training maps, the exact
value ``G(s, k)`` of "drive to frontier k, then follow the best-utility rule to the end". This
module asks whether a robot could estimate such values itself, at decision time, by imagining
the unseen building: it builds a map whose walls are the observed walls plus the unknown cells
that the ensemble predicts as walls (mean >= the predictor's plain cut), drives there to
frontier ``k`` and then ``horizon - 1`` more rule decisions, and scores ``k`` by the cells the
imagined LiDAR revealed per step driven. Three imagined maps:

- ``predicted``: observed walls plus predicted walls (the prediction plans);
- ``optimistic``: observed walls only, the unknown taken as free (no prediction: the baseline);
- ``truth``: the real walls (an upper bound for this scoring; not available to a robot);
- ``confident``: observed walls plus the unknown cells with mean >= :data:`CONFIDENT_WALL`
  (only the prediction's confident walls).

:func:`validate_held_out_buildings` validates the planners on real buildings that the predictor
has not seen (the KTH training maps, each predicted by its building-held-out ensemble), the
closest a validation gets to the test maps without using them.

The probe (:func:`probe`) replays the collected episodes of the rollout learner on their maps
with their predictor (``config.json`` of each folder; the decisions are deterministic, so the
replay reaches the same states: checked against the stored slot features), scores the No-Pred+ slots (the top 10 by utility, the rule's first) at every decision
and reports, against the exact ``G``: the mean within-decision Spearman rho, and the one-step
gain of taking the best-scored frontier (``G`` of it minus ``G`` of the rule's), beside the
oracle's. Training maps only (never a test map)::

    python -m mapexrl.lookahead --data weights/rollout/episodes --out results/lookahead
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from . import artifacts
from .config import Config
from .evaluation import _map
from .grid import UNKNOWN
from .imagined import (CONFIDENT_WALL, KINDS, LOOKAHEAD_SCORED, PLANNER_KINDS,  # noqa: F401
                       PROBE_KINDS, ImaginedSimulator, LookaheadPlanner, imagined_walls,
                       lookahead_scores)
from .maps import Map
from .planners import Planner, UtilityGreedy, run_episode
from .progress import tqdm
from .registry import make_planner, make_predictor, predictor_factory
from .rl.plus import VALIDATION_STARTS_SEED, check_not_test
from .rl.plus_rollout import RolloutConfig, collection_maps, paired_rewards
from .rl.plus_rollout import validate as ro_validate
from .rl.slots import SLOTS, plus_observation, union_slots
from .simulator import Simulator
from .sources import generated_map, maps_for
from .starts import draw_eval_starts
from .tables import mean_ci


def error_weights(sim: Simulator, decision) -> np.ndarray:
    """float64 [H, W]: for each unknown cell, the probability that the current prediction is
    wrong there (``1 - mean`` where the mean reaches the plain cut, ``Predictor.plain_cut``, else ``mean``); 0 on
    known cells."""
    mean = decision.mean.astype(np.float64)
    w = np.where(mean >= sim.predictor.plain_cut, 1.0 - mean, mean)
    w[sim.observed != UNKNOWN] = 0.0
    return w


def weighted_lookahead_scores(isim: ImaginedSimulator, decision, frontiers,
                              weights: np.ndarray) -> np.ndarray:
    """float64 [len(frontiers)]: for each frontier, the sum of ``weights`` over the cells a drive
    there reveals on ``isim``'s imagined map, per step driven (horizon 1; with weights 1 on the
    unknown cells, :func:`~mapexrl.imagined.lookahead_scores`)."""
    out = np.zeros(len(frontiers))
    for i, k in enumerate(frontiers):
        isim.copy_state()
        unknown0, steps0 = isim.observed == UNKNOWN, isim.steps
        isim.drive(decision, int(k))
        out[i] = float(weights[unknown0 & (isim.observed != UNKNOWN)].sum()) / max(
            isim.steps - steps0, 1)
    return out


class ErrorLookaheadPlanner(LookaheadPlanner):
    """Tried in session 15, not adopted: the optimistic lookahead (visibility without the
    predicted walls), each revealed cell weighted by the probability that the current prediction
    is wrong there (:func:`error_weights`), so that the prediction says what a view is worth and
    not what can be seen. ``--methods mapexrl.lookahead:ErrorLookaheadPlanner``."""

    def __init__(self):
        super().__init__("optimistic", 1)
        self.name = "lookahead_error_1"
        self.uses_prediction = True

    def choose(self, decision) -> int:
        sim = decision.sim
        if self._isim is None or self._isim.real is not sim:
            self._isim = ImaginedSimulator(sim)
        ks = union_slots(decision, sim.cfg, SLOTS["no_pred_plus"]).index
        ks = ks[ks >= 0]
        self._isim.imagine(imagined_walls(sim, decision, "optimistic"))
        score = weighted_lookahead_scores(self._isim, decision, ks, error_weights(sim, decision))
        return int(ks[int(np.argmax(score))])


def lookahead_planners(kinds, horizons, methods=()) -> dict[str, Planner]:
    """The rule, then one :class:`LookaheadPlanner` per kind and horizon, then the evaluation
    CLI's ``methods`` (:func:`~mapexrl.registry.make_planner`), by name."""
    planners: dict[str, Planner] = {"rule": UtilityGreedy()}
    for kind in kinds:
        for h in horizons:
            pl = LookaheadPlanner(kind, h)
            planners[pl.name] = pl
    for name in methods:
        planner = make_planner(name)
        key = planner.name if ":" in name else name  # package.module:Class -> its own name
        if key in planners or key == "utility_greedy":
            raise ValueError(f"method {name!r} is already among the planners")
        planners[key] = planner
    return planners


def write_validation(rewards: dict, out: str | Path, **meta) -> Path:
    """``validation.json`` (every reward, ``meta``) and ``validation.md`` (each planner's paired
    mean minus the rule, 95 % CI) in ``out``."""
    rule = np.asarray(rewards["rule"])
    rows = []
    for name, r in rewards.items():
        mean, half, n = mean_ci(np.asarray(r) - rule)
        rows.append({"planner": name, "mean_reward": float(np.mean(r)), "minus_rule": mean,
                     "minus_rule_ci95": half, "episodes": n})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "validation.json").write_text(json.dumps({"rows": rows, "rewards": rewards, **meta},
                                                    indent=1))
    lines = ["| planner | mean reward | minus the rule (95 % CI) | episodes |", "|---|---|---|---|"]
    lines += [f"| {r['planner']} | {r['mean_reward']:.1f} | {r['minus_rule']:+.1f} ± "
              f"{r['minus_rule_ci95']:.1f} | {r['episodes']} |" for r in rows]
    (out / "validation.md").write_text("\n".join(lines) + "\n")
    return out / "validation.md"


def validate_planners(kinds, horizons, out: str | Path, validation_starts: int = 6,
                      plans: range | None = None, progress: bool = True) -> Path:
    """Lookahead planners beside the rule, paired per start, on the validation plans of MapExRL+
    (rollout), or on the generated plans of seeds ``plans`` (never a test or evaluation map:
    checked); writes ``validation.json`` and ``validation.md``."""
    import torch
    torch.set_num_threads(1)
    planners = lookahead_planners(kinds, horizons)
    t0 = time.process_time()
    if plans is None:
        rewards = ro_validate(planners, replace(RolloutConfig(), validation_starts=validation_starts),
                              progress)
    else:
        maps = [generated_map(s) for s in plans]
        check_not_test(maps)
        starts = draw_eval_starts(maps, validation_starts, VALIDATION_STARTS_SEED)
        rewards = paired_rewards(planners, maps, starts, RolloutConfig().predictor, progress)
    return write_validation(rewards, out, validation_starts=validation_starts,
                            plans=None if plans is None else [plans.start, plans.stop],
                            cpu_s=time.process_time() - t0)


#: the predictor of the held-out-building validation: for each map, the ensemble that never saw
#: any floor of its building
HELD_OUT_PREDICTOR = "ensemble_held_out"


def validate_held_out_buildings(kinds, horizons, out: str | Path, starts_per_map: int = 3,
                                data_dir=None, progress: bool = True,
                                held_out_root: str | Path | None = None, methods=()) -> Path:
    """Lookahead planners beside the rule on the nine KTH *training* maps, each predicted by the
    ensemble trained without its building (:data:`HELD_OUT_PREDICTOR`, or those under
    ``held_out_root``, one folder per building): real buildings that the predictor has not seen,
    as on the test maps, without touching a test map (checked); ``methods``: evaluation methods
    run beside them (e.g. ``mapex``, ``mapexrl_plus``). Starts:
    ``starts_per_map`` per map, drawn with MapExRL+'s validation seed. One JSON file per start in
    ``out/episodes`` (resumable: a planner already run from a start is not rerun; a folder run
    with other predictors is an error), then ``validation.json``/``.md`` with the per-map
    means."""
    import torch
    torch.set_num_threads(1)
    maps = maps_for("train", data_dir, allow_generated=False).maps
    check_not_test(maps)
    planners = lookahead_planners(kinds, horizons, methods)
    starts = draw_eval_starts(maps, starts_per_map, VALIDATION_STARTS_SEED)
    name = HELD_OUT_PREDICTOR if held_out_root is None else f"{HELD_OUT_PREDICTOR}:{held_out_root}"
    factory = predictor_factory(name)
    label = HELD_OUT_PREDICTOR if held_out_root is None else f"{held_out_root}/<building>"
    folder = Path(out) / "episodes"
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(m, i, tuple(int(v) for v in c)) for m in maps for i, c in enumerate(starts[m.map_id])]
    rows = []
    for m, i, cell in tqdm(jobs, desc="held-out-building validation", disable=not progress):
        path = folder / f"{m.map_id}__{i:02d}.json"
        row = json.loads(path.read_text()) if path.exists() else {
            "map": m.map_id, "start_index": i, "start": list(cell), "predictor": label,
            "rewards": {}, "cpu_s": {}}
        if row.get("predictor", HELD_OUT_PREDICTOR) != label:
            raise ValueError(f"{path}: run with the predictor {row.get('predictor')!r}, not "
                             f"{label!r}; use another --out")
        todo = [name for name in planners if name not in row["rewards"]]
        if not todo:
            rows.append(row)
            continue
        sim = Simulator(m, factory(m), Config())
        for name in todo:
            planner = planners[name]
            c0 = time.process_time()
            row["rewards"][name] = float(run_episode(sim, planner, cell)["reward"])
            row["cpu_s"][name] = time.process_time() - c0
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(row, indent=1))
        tmp.replace(path)
        rows.append(row)
    rewards = {name: [r["rewards"][name] for r in rows] for name in planners}
    per_map = {m.map_id: {name: float(np.mean([r["rewards"][name] - r["rewards"]["rule"]
                                               for r in rows if r["map"] == m.map_id]))
                          for name in planners} for m in maps}
    cpu = {name: float(sum(r["cpu_s"][name] for r in rows)) for name in planners}
    return write_validation(rewards, out, predictor=label,
                            starts_per_map=starts_per_map, maps=[m.map_id for m in maps],
                            minus_rule_per_map=per_map, cpu_s=cpu)


#: the committed Table II episodes whose maps and starts the test-map evaluation repeats
TABLE_EPISODES = Path(__file__).resolve().parents[1] / "results" / "evaluation" / "ensemble" / "episodes.csv"


def _table_map(map_id: str, data_dir) -> Map:
    """A map of an evaluation table: a generated plan by its seed (``gen_<seed>``) or a KTH map."""
    return generated_map(int(map_id[4:])) if map_id.startswith("gen_") else _map(map_id, data_dir)


def evaluate_on_table_starts(kind: str | None, horizon: int | None, out: str | Path, data_dir=None,
                             worker: int = 0, workers: int = 1, progress: bool = True,
                             table: str | Path | None = None, method: str | None = None) -> Path:
    """Run :class:`LookaheadPlanner` ``(kind, horizon)`` (or the evaluation method ``method``, e.g.
    ``mapexrl.rl.plus_lookahead:MapExRLPlusLookaheadPlanner``) from the maps and starts of the
    committed ``utility_greedy`` episodes of ``table`` (default :data:`TABLE_EPISODES`, Table II's
    75 test episodes), with the committed ensemble; one JSON row per episode in ``out``
    (resumable; ``worker`` of ``workers`` takes every workers-th episode; a trained policy's file
    hash is in each row). Nothing is chosen on these maps."""
    import pandas as pd
    import torch
    torch.set_num_threads(1)
    table = Path(TABLE_EPISODES if table is None else table)
    rows = pd.read_csv(table)
    base = rows[rows.method == "utility_greedy"].sort_values(["map", "start_index"])
    if base.empty:
        raise FileNotFoundError(f"{table}: no utility_greedy episodes")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    planner = make_planner(method) if method else LookaheadPlanner(kind, horizon)
    policy = getattr(planner, "policy_path", None)
    policy_sha = artifacts.content_sha([policy]) if policy else ""
    jobs = list(base.itertuples())[worker::workers]
    for r in tqdm(jobs, desc=f"{planner.name} from {table.parent.name}'s starts", disable=not progress):
        path = out / f"{planner.name}__{r.map}__{int(r.start_index):02d}.json"
        if path.exists():
            if json.loads(path.read_text()).get("policy_sha", "") != policy_sha:
                raise ValueError(f"{path}: run with another policy file; use another --out")
            continue
        m = _table_map(r.map, data_dir)
        sim = Simulator(m, make_predictor("ensemble", m), Config())
        c0 = time.process_time()
        summary = run_episode(sim, planner, (int(r.start_row), int(r.start_col)))
        row = {"method": planner.name, "map": r.map, "paper_name": r.paper_name,
               "start_index": int(r.start_index), "reward": float(summary["reward"]),
               "final_iou": float(summary["final_iou"]), "distance_m": float(summary["distance_m"]),
               "decisions": int(summary["decisions"]), "cpu_s": time.process_time() - c0,
               "policy_sha": policy_sha}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(row, indent=1))
        tmp.replace(path)
    return out


def paired_table(folders, out: str | Path, against=("utility_greedy", "mapex", "mapexrl_plus"),
                 table: str | Path | None = None) -> Path:
    """Markdown: each lookahead planner's reward beside the committed rows of ``against`` in
    ``table`` (default: Table II's) on the same episodes (paired mean difference and its 95 % CI,
    per map too). A name of ``against`` that the table lacks is looked up among the folders'
    own rows (e.g. ``lookahead_optimistic_1`` beside a learned planner)."""
    import pandas as pd
    rows = [json.loads(f.read_text()) for d in folders for f in sorted(Path(d).glob("*.json"))]
    if not rows:
        raise FileNotFoundError(f"no evaluated episodes in {list(folders)}")
    mine = pd.DataFrame(rows)
    table = pd.read_csv(TABLE_EPISODES if table is None else table)
    lines = ["| planner | episodes | mean reward | " + " | ".join(f"minus {a} (95 % CI)" for a in against)
             + " | per map (minus " + against[0] + ") |", "|---|---|---|" + "---|" * len(against) + "---|"]
    key = ["map", "start_index"]
    refs = {a: (table if (table.method == a).any() else mine).query("method == @a")
            .set_index(key).reward for a in against}
    missing = [a for a, ref in refs.items() if ref.empty]
    if missing:
        raise ValueError(f"no episodes of {missing} in the table or the folders")
    for name, g in mine.groupby("method"):
        g = g.assign(paper_name=g.paper_name.astype("string").fillna(""))
        mine_r = g.set_index(key).reward
        diffs = {a: mine_r - ref.reindex(mine_r.index) for a, ref in refs.items()}
        cells = []
        for a in against:
            mean, half, n = mean_ci(diffs[a].to_numpy())
            cells.append(f"{mean:+.1f} ± {half:.1f} (n = {n})")
        first = diffs[against[0]]
        per_map = [f"{paper or mp} {first.loc[gm.set_index(key).index].mean():+.0f} ({len(gm)})"
                   for (mp, paper), gm in g.groupby(["map", "paper_name"])]
        lines.append(f"| {name} | {len(g)} | {g.reward.mean():.1f} | " + " | ".join(cells)
                     + " | " + ", ".join(per_map) + " |")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out


@dataclass(frozen=True)
class ProbeConfig:
    horizon: int = 3
    kinds: tuple[str, ...] = PROBE_KINDS
    max_episodes: int | None = None
    threads: int = 1


def collection_config(folder: Path) -> RolloutConfig:
    """The :class:`RolloutConfig` a folder of episodes was collected with (its config.json)."""
    path = Path(folder) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path}: missing; a folder written by "
                                "python -m mapexrl.rl.plus_rollout collect has one")
    saved = json.loads(path.read_text())
    return RolloutConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()
                            if k in RolloutConfig.__dataclass_fields__})


def replay_episode(path: Path, maps: dict[str, Map], factory, cfg: ProbeConfig) -> dict:
    """Replay one collected episode; per decision the exact G and the rule's slot (No-Pred+
    slots), the utility score and the lookahead scores of every imagined map."""
    with np.load(path) as z:
        rec = {k: z[k] for k in ("G_n", "rule_n", "taken_n", "taken_p", "slots_n", "slots_p",
                                 "start", "map_id")}
    m = maps[str(rec["map_id"])]
    sim = Simulator(m, factory(m), Config())
    isim = ImaginedSimulator(sim)
    sim.reset(tuple(int(v) for v in rec["start"]))
    d = sim.decide()
    rows = []
    for t in range(len(rec["G_n"])):
        if d is None:
            raise RuntimeError(f"{path}: the replay ended at decision {t} of {len(rec['G_n'])}")
        obs_n, slots_n = plus_observation(d, sim.cfg, False, SLOTS["no_pred_plus"])
        obs_p, slots_p = plus_observation(d, sim.cfg, True, SLOTS["mapexrl_plus"])
        if not (np.allclose(obs_n["slots"], rec["slots_n"][t], atol=1e-5)
                and np.allclose(obs_p["slots"], rec["slots_p"][t], atol=1e-5)):
            raise RuntimeError(f"{path}: the replay left the collected episode at decision {t}")
        ks = slots_n.index[slots_n.valid]
        row = {"G": rec["G_n"][t][slots_n.valid], "rule": int(rec["rule_n"][t]),
               "utility": d.utility[ks]}
        for kind in cfg.kinds:
            isim.imagine(imagined_walls(sim, d, kind))
            row[kind] = lookahead_scores(isim, d, ks, cfg.horizon)
        rows.append(row)
        tn, tp = int(rec["taken_n"][t]), int(rec["taken_p"][t])
        choice = int(slots_n.index[tn]) if tn >= 0 else int(slots_p.index[tp])
        sim.drive(d, choice)
        d = sim.decide()
    return {"map_id": m.map_id, "file": path.name, "rows": rows}


def score_table(episodes: list[dict], kinds, horizon: int) -> list[dict]:
    """Per score: mean within-decision Spearman rho with G, and the one-step gain of its best
    frontier over the rule's (mean G difference), over decisions with >= 3 frontiers."""
    scores = [("utility", None)] + [(k, h) for k in kinds for h in range(horizon)]
    rows = []
    decisions = [r for e in episodes for r in e["rows"] if len(r["G"]) >= 3]
    for name, h in scores:
        rho, gain = [], []
        for r in decisions:
            s = r[name] if h is None else r[name][:, h]
            G = r["G"]
            if np.ptp(s) > 0 and np.ptp(G) > 0:
                rho.append(spearmanr(s, G).statistic)
            gain.append(G[int(np.argmax(s))] - G[r["rule"]])
        gain = np.asarray(gain)
        rows.append({"score": name if h is None else f"{name}, {h + 1} decision(s)",
                     "rho": float(np.mean(rho)), "rho_decisions": len(rho),
                     "one_step_gain": float(gain.mean()),
                     "one_step_gain_se": float(gain.std(ddof=1) / np.sqrt(len(gain))),
                     "decisions": len(gain)})
    oracle = np.asarray([r["G"].max() - r["G"][r["rule"]] for r in decisions])
    rows.append({"score": "oracle (best G)", "rho": 1.0, "rho_decisions": len(decisions),
                 "one_step_gain": float(oracle.mean()),
                 "one_step_gain_se": float(oracle.std(ddof=1) / np.sqrt(len(oracle))),
                 "decisions": len(oracle)})
    return rows


def probe(data_dirs, out_dir, cfg: ProbeConfig = ProbeConfig(), data_dir=None,
          progress: bool = True) -> Path:
    """Replay the collected episodes of ``data_dirs``, score and tabulate (module docstring);
    writes ``probe.json`` and ``probe.md`` into ``out_dir``; resumable per episode."""
    import torch
    torch.set_num_threads(cfg.threads)
    files = sorted(p for d in data_dirs for p in Path(d).glob("episode_*.npz"))
    if not files:
        raise FileNotFoundError(f"no collected episodes (episode_*.npz) in {list(data_dirs)}")
    files = files[:cfg.max_episodes]
    setups = {}   # per folder: its maps and predictor, as collected
    for d in {f.parent for f in files}:
        rc = collection_config(d)
        setups[d] = ({m.map_id: m for m in collection_maps(rc, data_dir)},
                     predictor_factory(rc.predictor))
    out = Path(out_dir)
    parts = out / "episodes"
    parts.mkdir(parents=True, exist_ok=True)
    t0 = time.process_time()
    episodes = []
    for f in tqdm(files, desc="lookahead probe", disable=not progress):
        part = parts / f"{f.parent.name}_{f.stem}.json"
        if part.exists():
            ep = json.loads(part.read_text())
            for r in ep["rows"]:
                for k, v in r.items():
                    if isinstance(v, list):
                        r[k] = np.asarray(v)
        else:
            c0 = time.process_time()
            ep = replay_episode(f, *setups[f.parent], cfg=cfg)
            ep["cpu_s"] = time.process_time() - c0
            part.write_text(json.dumps({**ep, "rows": [
                {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
                for r in ep["rows"]]}))
        episodes.append(ep)
    table = score_table(episodes, cfg.kinds, cfg.horizon)
    info = {"config": {**cfg.__dict__, "kinds": list(cfg.kinds)},
            "data": [str(d) for d in data_dirs], "episodes": len(episodes),
            "cpu_s_this_run": time.process_time() - t0,
            "cpu_s_episodes": float(sum(e.get("cpu_s", 0.0) for e in episodes)),
            "table": table}
    (out / "probe.json").write_text(json.dumps(info, indent=1))
    lines = [f"Lookahead on imagined maps against the exact rollout values ({len(episodes)} episodes, "
             f"{table[0]['decisions']} decisions with >= 3 frontiers, No-Pred+ slots).", "",
             "| score | Spearman rho with G (mean over decisions) | one-step gain over the rule "
             "(G points, ± s.e.) |", "|---|---|---|"]
    for r in table:
        lines.append(f"| {r['score']} | {r['rho']:.3f} | {r['one_step_gain']:+.1f} ± "
                     f"{r['one_step_gain_se']:.1f} |")
    (out / "probe.md").write_text("\n".join(lines) + "\n")
    return out / "probe.md"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mapexrl.lookahead", description=__doc__.split("\n")[0])
    p.add_argument("--data", nargs="+", help="folders of collected rollout episodes (the probe)")
    p.add_argument("--out", required=True)
    p.add_argument("--horizon", type=int, default=ProbeConfig.horizon)
    p.add_argument("--kinds", nargs="+", choices=PLANNER_KINDS, default=list(PROBE_KINDS))
    p.add_argument("--max-episodes", type=int)
    p.add_argument("--data-dir", help="folder of KTH maps")
    p.add_argument("--validate", type=int, nargs="+", metavar="HORIZON",
                   help="instead of the probe: lookahead planners of these horizons beside the "
                        "rule on the validation plans")
    p.add_argument("--validation-starts", type=int, default=6)
    p.add_argument("--held-out-buildings", action="store_true",
                   help="with --validate: on the nine KTH training maps, each predicted by the "
                        "ensemble trained without its building (--validation-starts per map)")
    p.add_argument("--methods", nargs="+", default=[],
                   help="with --held-out-buildings: evaluation methods to run beside the planners")
    p.add_argument("--held-out-root", help="with --held-out-buildings: the folder of those "
                                           "ensembles, one per building (default: the committed "
                                           "weights/predictor_held_out)")
    p.add_argument("--test-starts", nargs=2, metavar=("KIND", "HORIZON"),
                   help="instead of the probe: run that lookahead planner from the starts of "
                        "--table (default: Table II's 75 test episodes; resumable; "
                        "--worker/--workers split it)")
    p.add_argument("--test-method", help="instead of the probe: run this evaluation method "
                                         "(e.g. package.module:Class) from the starts of --table")
    p.add_argument("--table", help="episodes.csv whose utility_greedy maps and starts --test-starts "
                                   "repeats and --pair compares with (default: Table II's)")
    p.add_argument("--worker", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--pair", nargs="+", metavar="FOLDER",
                   help="instead of the probe: the paired table of --test-starts folders -> --out")
    p.add_argument("--against", nargs="+", default=["utility_greedy", "mapex", "mapexrl_plus"],
                   help="with --pair: the methods to pair with (the table's, or the folders')")
    p.add_argument("--plans", help="validate on the generated plans of seeds A-B (A..B-1) "
                                   "instead of the validation plans")
    a = p.parse_args(argv)
    cfg = ProbeConfig(a.horizon, tuple(a.kinds), a.max_episodes)
    try:
        if a.pair:
            print(f"wrote {paired_table(a.pair, a.out, against=tuple(a.against), table=a.table)}")
        elif a.test_starts or a.test_method:
            if a.test_starts and a.test_method:
                raise ValueError("--test-starts and --test-method exclude each other")
            kind, h = a.test_starts or (None, None)
            print(f"wrote {evaluate_on_table_starts(kind, h and int(h), a.out, a.data_dir, a.worker, a.workers, table=a.table, method=a.test_method)}")
        elif a.validate:
            plans = None
            if a.held_out_buildings:
                if a.plans:
                    raise ValueError("--held-out-buildings and --plans exclude each other")
                print(f"wrote {validate_held_out_buildings(a.kinds, a.validate, a.out, a.validation_starts, a.data_dir, held_out_root=a.held_out_root, methods=a.methods)}")
                return 0
            if a.plans:
                try:
                    lo, hi = (int(x) for x in a.plans.split("-"))
                except ValueError:
                    raise ValueError(f"--plans {a.plans!r}: expected A-B (seeds A..B-1)") from None
                plans = range(lo, hi)
            print(f"wrote {validate_planners(a.kinds, a.validate, a.out, a.validation_starts, plans)}")
        elif not a.data:
            raise ValueError("--data (the probe) or --validate is needed")
        else:
            print(f"wrote {probe(a.data, a.out, cfg, a.data_dir)}")
    except (FileNotFoundError, ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
