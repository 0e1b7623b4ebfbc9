"""The planning-value benchmark (issue 14): how well a frontier score ranks the frontiers by what
visiting them would actually teach the predicted map.

Protocol (the same for every predictor):

* Episodes: Nearest Frontier from the first ``starts_per_map`` (2) fixed evaluation starts of
  each test map, with the predictor under test (Nearest ignores the prediction, so every
  predictor is scored on the same trajectories, and so is every stop rule).
* Decisions: every ``decision_every``-th (3rd) decision of an episode, counting from its first,
  at most ``max_decisions`` (8) per episode, and only when it has at least ``min_candidates`` (4)
  reachable candidates (``Decision.candidate``).
* **Realised gain** of a candidate: the cells that one ground-truth LiDAR scan from its approach
  cell sees, that are unknown now and that the current prediction has wrong under the metric's
  tolerance (:func:`wrong_cells`), divided by the A* path length (metres, at least one cell).
* Per decision, Spearman's rho between a score and the realised gain over the candidates; a
  constant score ranks nothing and gets rho = 0; a decision whose gains are all equal is left out.
  Figures average over decisions.

Figures (names as in ``results/benchmarks.json``; :func:`figures`):

* ``frontier_rank_rho_prediction`` / ``frontier_rank_rho_utility``: mean rho of the prediction
  score / the utility score;
* ``frontier_rank_rho_gap_ci_low``: lower end of the paired bootstrap 95 % CI (over decisions)
  of the mean of rho_prediction - rho_utility;
* ``frontier_rank_top1_prediction``: realised gain of the prediction score's best candidate
  divided by the best realised gain, mean over decisions whose best gain is > 0;
* ``prediction_visible_ratio``: median over candidates of (distinct cells visited by the
  prediction score's raycast) / (distinct cells that raycast visits on the ground truth, i.e.
  truly visible from the centre with the same 250 beams and 20 m), known cells included;
  ``prediction_visible_unknown_ratio``: the same with the cells unknown now only (those whose
  variance the score can count);
* ``predictor_free_unknown_mean_p``: mean predicted wall probability on the unknown cells that
  are truly free and inside the building footprint (``Map.building_mask``), mean over decisions.

``python -m mapexrl.planning_value --predictor NAME`` prints the figures for any predictor name
of :mod:`mapexrl.predictors` (``ensemble``, ``ensemble:DIR``, ``ensemble_held_out``, ...);
:func:`planning_value` takes a name, a ``Map -> Predictor`` factory or a predictor.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence, Union

import numpy as np
from scipy import stats

from .config import PREDICTION_STOP_RULES, PREDICTION_UNCERTAINTIES, Config
from .evaluation import load_eval_starts
from .grid import OCCUPIED, UNKNOWN
from .lidar import Lidar
from .imagined import LOOKAHEAD_SCORED, ImaginedSimulator, imagined_walls, lookahead_scores
from .maps import Map
from .metrics import IoUMetric, dilate
from .planners import NearestFrontier
from .predictors import Predictor
from .registry import make_predictor
from .scoring import UNCERTAINTY_FIELDS, FrontierRaycaster, uncertainty_fields
from .simulator import Decision, Simulator
from .sources import generated_map, maps_for
from .progress import tqdm
from .walls import predicted_walls

PredictorSpec = Union[str, Predictor, Callable[[Map], Predictor]]


@dataclass(frozen=True)
class PlanningValueConfig:
    """The benchmark's protocol (module docstring); the defaults are issue 14's."""

    starts_per_map: int = 2
    """Nearest episodes per map, from the first fixed evaluation starts."""
    decision_every: int = 3
    """Sample decisions 0, k, 2k, ... of an episode."""
    max_decisions: int = 8
    """At most this many sampled decisions per episode."""
    min_candidates: int = 4
    """A decision is sampled only with at least this many reachable candidates."""
    n_bootstrap: int = 10_000
    """Resamples of the paired bootstrap CI."""
    seed: int = 0
    """Seed of the bootstrap."""
    stop_rules: tuple[str, ...] = PREDICTION_STOP_RULES
    """Prediction-score stop rules scored on the same decisions."""
    uncertainties: tuple[str, ...] = PREDICTION_UNCERTAINTIES
    """What the prediction score sums (``ScoringConfig.prediction_uncertainty``), each scored
    with every stop rule on the same decisions."""
    lookahead_horizon: int = 0
    """Also score the candidates by a lookahead of this many decisions on the imagined predicted
    and optimistic maps (:mod:`mapexrl.lookahead`; 0: not scored); :func:`lookahead_figures`."""


@dataclass
class DecisionSample:
    """What one sampled decision contributes; arrays run over its C candidates."""

    map_id: str
    start_index: int
    decision: int
    gain: np.ndarray
    """float64 [C] realised gain (cells per metre)."""
    utility: np.ndarray
    """float64 [C] utility score."""
    prediction: dict = field(default_factory=dict)
    """(stop rule, uncertainty) -> float64 [C] prediction score (visible uncertainty / path
    metres)."""
    visited: dict = field(default_factory=dict)
    """stop rule -> int64 [C, 2] cells visited by the prediction raycast (all, unknown now)."""
    truly_visible: np.ndarray | None = None
    """int64 [C, 2] cells the same raycast visits on the ground truth (all, unknown now)."""
    free_unknown_mean_p: float = math.nan
    """Mean predicted wall probability on unknown, truly free building cells."""
    lookahead: dict = field(default_factory=dict)
    """imagined map kind -> float64 [C] lookahead score (``pv.lookahead_horizon`` > 0 only)."""


def wrong_cells(mean: np.ndarray, observed: np.ndarray, metric: IoUMetric) -> np.ndarray:
    """bool [H, W]: cells the IoU of SPEC section 5 counts against ``mean`` (float [H, W]) given
    ``observed``: true walls with no predicted wall within the dilation (FN), and predicted walls
    in a room with no true wall within it (FP). P_m as the metric builds it (observed cells take
    their observed value)."""
    unknown = observed == UNKNOWN
    p_m = np.where(unknown, predicted_walls(mean, metric.threshold, metric.rule), observed == OCCUPIED)
    p_d = dilate(p_m, metric.cfg.dilation_cells)
    g = metric.ground_truth
    return (g & ~p_d) | (~g & p_m & metric.valid & ~metric.ground_truth_dilated)


def realised_gain(decision: Decision, lidar: Lidar, ground_truth: np.ndarray,
                  wrong: np.ndarray) -> np.ndarray:
    """float64 [K]: per frontier of ``decision``, the unknown cells that a ground-truth scan at
    its approach cell sees and that are in ``wrong``, per metre of path (NaN off candidates).
    An approach cell may be unknown; where it is a true wall the scan is made from the frontier
    centre (a free cell) instead."""
    out = np.full(len(decision), np.nan)
    scratch = np.empty(ground_truth.shape, np.float32)  # the scan writes here; unused
    unknown_wrong = ((decision.observed == UNKNOWN) & wrong).reshape(-1)
    for k in np.flatnonzero(decision.candidate):
        pose = decision.approach[k]
        if ground_truth[pose[0], pose[1]]:  # an unknown approach cell that is a wall: the robot
            pose = decision.centres[k]      # stops short of it; scan from the (free) centre
        seen = lidar.scan(ground_truth, scratch, pose)
        cells = np.concatenate([seen.free, seen.hit])
        out[k] = unknown_wrong[cells].sum() / max(decision.path_m[k], decision.resolution_m)
    return out


def spearman(score: np.ndarray, gain: np.ndarray) -> float:
    """Spearman's rho of ``score`` against ``gain``; 0 for a constant score, NaN for constant
    gains (nothing to rank) or fewer than two items."""
    score, gain = np.asarray(score, float), np.asarray(gain, float)
    if len(gain) < 2 or np.ptp(gain) == 0:
        return math.nan
    if np.ptp(score) == 0:
        return 0.0
    return float(stats.spearmanr(score, gain).statistic)


def top1_ratio(score: np.ndarray, gain: np.ndarray) -> float:
    """Realised gain of the best-scored item (first on ties) / the best gain; NaN when no gain."""
    best = float(np.max(gain))
    return float(gain[int(np.argmax(score))]) / best if best > 0 else math.nan


def paired_bootstrap_ci(a: np.ndarray, b: np.ndarray, n: int = 10_000, seed: int = 0,
                        level: float = 0.95) -> tuple[float, float]:
    """Percentile CI of mean(a - b), resampling the pairs with replacement (seeded)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    if len(d) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(n, len(d)))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def _predictor_for(spec: PredictorSpec, m: Map) -> Predictor:
    if isinstance(spec, str):
        return make_predictor(spec, m)
    if isinstance(spec, Predictor):
        return spec
    return spec(m)


def _sample(sim: Simulator, d: Decision, raycasters: dict, truth: FrontierRaycaster,
            lidar: Lidar, start_index: int, index: int, lookahead_horizon: int = 0
            ) -> DecisionSample:
    m = sim.map
    c = d.candidate
    wrong = wrong_cells(d.mean, d.observed, sim.metric)
    gain = realised_gain(d, lidar, m.ground_truth, wrong)[c]
    centres = d.centres[c]
    path_m = np.maximum(d.path_m[c], d.resolution_m)
    s = DecisionSample(map_id=m.map_id, start_index=start_index, decision=index, gain=gain,
                       utility=d.utility[c])
    fields = uncertainty_fields(d.observed, d.mean, d.variance)
    for rule, rc in raycasters.items():
        _, sums, visited = rc.raycast(d.observed, d.mean, fields, centres)
        for j, unc in enumerate(UNCERTAINTY_FIELDS):
            s.prediction[rule, unc] = sums[:, j] / path_m
        s.visited[rule] = visited
    truth_mean = m.ground_truth.astype(np.float32)
    s.truly_visible = truth.raycast(d.observed, truth_mean, truth_mean, centres)[2]
    free_unknown = (d.observed == UNKNOWN) & ~m.ground_truth & m.building_mask
    if free_unknown.any():
        s.free_unknown_mean_p = float(np.mean(d.mean[free_unknown]))
    if lookahead_horizon:
        isim = ImaginedSimulator(sim)
        for kind in LOOKAHEAD_SCORED:
            isim.imagine(imagined_walls(sim, d, kind))
            s.lookahead[kind] = lookahead_scores(isim, d, np.flatnonzero(c), lookahead_horizon)[:, -1]
    return s


def collect(predictor: PredictorSpec, maps_: Sequence[Map], starts: dict, cfg: Config = Config(),
            pv: PlanningValueConfig = PlanningValueConfig(), progress: bool = True
            ) -> list[DecisionSample]:
    """Run the Nearest episodes and sample their decisions (module docstring).

    Args:
        predictor: a predictor name, a ``Map -> Predictor`` factory, or a predictor.
        maps_: the maps; ``starts``: map id -> int [n, 2] start cells (the first
            ``pv.starts_per_map`` are used).
        cfg: the simulator's configuration (its scoring rule is replaced by ``pv.stop_rules``).
    """

    samples: list[DecisionSample] = []
    jobs = [(m, i, s) for m in maps_ for i, s in enumerate(np.asarray(starts[m.map_id])[:pv.starts_per_map])]
    for m, i, start in tqdm(jobs, desc="planning value: Nearest episodes", disable=not progress,
                            unit="ep"):
        sim = Simulator(m, _predictor_for(predictor, m), cfg)
        raycasters = {rule: FrontierRaycaster(m.shape, dataclasses.replace(
            cfg.scoring, prediction_stop_rule=rule), m.resolution_m) for rule in pv.stop_rules}
        truth = FrontierRaycaster(m.shape, dataclasses.replace(
            cfg.scoring, prediction_stop_rule="per_cell"), m.resolution_m)
        lidar = Lidar(m.shape, cfg.lidar, cfg.grid)
        planner = NearestFrontier()
        sim.reset(start)
        taken = 0
        while taken < pv.max_decisions:
            d = sim.decide()
            if d is None:
                break
            index = sim.decisions - 1
            if index % pv.decision_every == 0 and d.candidate.sum() >= pv.min_candidates:
                samples.append(_sample(sim, d, raycasters, truth, lidar, i, index,
                                       pv.lookahead_horizon))
                taken += 1
            sim.drive(d, planner.choose(d))
    return samples


def figures(samples: Sequence[DecisionSample], rule: str = "per_cell",
            pv: PlanningValueConfig = PlanningValueConfig(), uncertainty: str = "total"
            ) -> dict[str, float]:
    """The benchmark's figures (module docstring) for one stop rule and one uncertainty, plus the
    number of decisions they rest on (``frontier_rank_decisions``)."""
    rho_p, rho_u, top1, ratios, ratios_unknown, free_p = [], [], [], [], [], []
    for s in samples:
        score = s.prediction[rule, uncertainty]
        rp, ru = spearman(score, s.gain), spearman(s.utility, s.gain)
        if not math.isnan(rp):
            rho_p.append(rp)
            rho_u.append(ru)
        t = top1_ratio(score, s.gain)
        if not math.isnan(t):
            top1.append(t)
        ratio = s.visited[rule] / np.maximum(s.truly_visible, 1)
        ratios.append(ratio[:, 0])
        ratios_unknown.append(ratio[:, 1])
        free_p.append(s.free_unknown_mean_p)
    lo, _ = paired_bootstrap_ci(np.array(rho_p), np.array(rho_u), pv.n_bootstrap, pv.seed)
    nan = math.nan
    return {
        "frontier_rank_rho_prediction": float(np.mean(rho_p)) if rho_p else nan,
        "frontier_rank_rho_utility": float(np.mean(rho_u)) if rho_u else nan,
        "frontier_rank_rho_gap_ci_low": lo,
        "frontier_rank_top1_prediction": float(np.mean(top1)) if top1 else nan,
        "prediction_visible_ratio": float(np.median(np.concatenate(ratios))) if ratios else nan,
        "prediction_visible_unknown_ratio":
            float(np.median(np.concatenate(ratios_unknown))) if ratios else nan,
        "predictor_free_unknown_mean_p": float(np.nanmean(free_p)) if free_p else nan,
        "frontier_rank_decisions": float(len(rho_p)),
    }


def lookahead_figures(samples: Sequence[DecisionSample], pv: PlanningValueConfig = PlanningValueConfig()
                      ) -> dict[str, float]:
    """For samples with lookahead scores: ``frontier_rank_rho_lookahead_<kind>`` and
    ``frontier_rank_top1_lookahead_<kind>`` per imagined map, and
    ``frontier_rank_lookahead_gap_ci_low`` (lower end of the paired bootstrap 95 % CI of
    rho_lookahead_predicted - rho_utility); {} without them."""
    samples = [s for s in samples if s.lookahead]
    if not samples:
        return {}
    out: dict[str, float] = {}
    rhos = {}
    for kind in samples[0].lookahead:
        rho, rho_u, top1 = [], [], []
        for s in samples:
            r = spearman(s.lookahead[kind], s.gain)
            if not math.isnan(r):
                rho.append(r)
                rho_u.append(spearman(s.utility, s.gain))
            t = top1_ratio(s.lookahead[kind], s.gain)
            if not math.isnan(t):
                top1.append(t)
        rhos[kind] = (np.array(rho), np.array(rho_u))
        out[f"frontier_rank_rho_lookahead_{kind}"] = float(np.mean(rho)) if rho else math.nan
        out[f"frontier_rank_top1_lookahead_{kind}"] = float(np.mean(top1)) if top1 else math.nan
    if "predicted" in rhos:
        out["frontier_rank_lookahead_gap_ci_low"] = paired_bootstrap_ci(
            *rhos["predicted"], pv.n_bootstrap, pv.seed)[0]
    return out


def planning_value(predictor: PredictorSpec = "ensemble", maps_: Sequence[Map] | None = None,
                   cfg: Config = Config(), pv: PlanningValueConfig = PlanningValueConfig(),
                   progress: bool = True) -> dict[tuple[str, str], dict[str, float]]:
    """Score ``predictor`` (a name such as ``"ensemble"``, ``"ensemble:DIR"``,
    ``"ensemble_held_out"``, a ``Map -> Predictor`` factory, or a predictor) on the test maps
    (or ``maps_``, drawing starts for maps without fixed ones). Returns (stop rule, uncertainty)
    -> figures."""
    if maps_ is None:
        maps_ = maps_for("test").maps
    starts = load_eval_starts(maps_, n=pv.starts_per_map)
    samples = collect(predictor, maps_, starts, cfg, pv, progress)
    out = {(rule, unc): figures(samples, rule, pv, unc)
           for rule in pv.stop_rules for unc in pv.uncertainties}
    extra = lookahead_figures(samples, pv)
    if extra:   # the same for every variant: with the defaults' figures only
        out.setdefault(("per_cell", "total"), {}).update(extra)
    return out


def variant_suffix(rule: str, uncertainty: str) -> str:
    """The suffix of a variant's figures in ``results/benchmarks.json``: none for the defaults
    (per-cell stop, total variance), else ``_<rule>`` and / or ``_<uncertainty>``."""
    return "".join(f"_{x}" for x, default in ((rule, "per_cell"), (uncertainty, "total"))
                   if x != default)


def parse_maps(spec: str, data_dir=None) -> list[Map]:
    """The maps of ``--maps``: a split (``test``, ``train``) or generated plans by seed,
    ``generated:A-B`` (seeds A..B-1), for choosing a score on maps that are not test maps."""
    if spec.startswith("generated:"):
        try:
            a, b = (int(x) for x in spec.split(":", 1)[1].split("-"))
        except ValueError:
            raise SystemExit(f"--maps {spec!r}: expected generated:A-B (seeds A..B-1)") from None
        if b <= a:
            raise SystemExit(f"--maps {spec!r}: no seeds in {a}..{b - 1}")
        return [generated_map(s) for s in range(a, b)]
    if spec not in ("test", "train"):
        raise SystemExit(f"--maps {spec!r}: expected test, train or generated:A-B")
    return maps_for(spec, data_dir).maps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.planning_value",
                                 description="Planning-value figures of a predictor (issue 14).")
    ap.add_argument("--predictor", default="ensemble",
                    help="predictor name: ensemble, ensemble:DIR, ensemble_held_out, ...")
    ap.add_argument("--maps", default="test",
                    help="test (default), train, or generated:A-B (generated plans, seeds A..B-1)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--lookahead", type=int, default=0, metavar="H",
                    help="also score a lookahead of H decisions on imagined maps (mapexrl.lookahead)")
    args = ap.parse_args(argv)
    result = planning_value(args.predictor, parse_maps(args.maps),
                            pv=PlanningValueConfig(lookahead_horizon=args.lookahead))
    for (rule, unc), figs in result.items():
        print(f"stop rule {rule}, uncertainty {unc}:")
        for k, v in figs.items():
            print(f"  {k}: {v:.4g}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(
            {"command": "python -m mapexrl.planning_value " + " ".join(sys.argv[1:] if argv is None else argv),
             "figures": {f"{rule}/{unc}": figs for (rule, unc), figs in result.items()}},
            indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
