"""Planning value of a predictor (issue 14, ``mapexrl.planning_value``): how well the prediction
score ranks the frontiers of Nearest episodes by their realised gain, beside the utility score.

Suite ``planning_value``: the committed ensemble, with the defaults (per-cell stop rule, total
predictive variance: the figures' plain names), with the across-member variance (suffix
``_variance``, the paper's score), with the accumulating rule (``_accumulate``) and both
(``_accumulate_variance``). Suite
``planning_value_held_out``: the building-held-out ensembles (suffix ``_held_out``), each test map
scored with the ensemble that never saw its building. Any other predictor:
``mapexrl.planning_value.planning_value(name_or_predictor)``.
"""
from __future__ import annotations

from mapexrl.planning_value import PlanningValueConfig, planning_value, variant_suffix
from mapexrl.prediction.ensemble import DEFAULT_WEIGHTS

from .core import fig
from .predictor_ffc import FFC_HELD_OUT_ROOT

#: issue 14's bars
TARGETS = {
    "frontier_rank_rho_prediction": ">= 0.60",
    "frontier_rank_rho_utility": "<= frontier_rank_rho_prediction - 0.08",
    "frontier_rank_rho_gap_ci_low": "> 0",
    "frontier_rank_top1_prediction": ">= 0.65",
    "prediction_visible_ratio": "0.7 - 1.3",
    "predictor_free_unknown_mean_p": "<= 0.10",
}
UNITS = {
    "frontier_rank_rho_prediction": "Spearman rho", "frontier_rank_rho_utility": "Spearman rho",
    "frontier_rank_rho_gap_ci_low": "Spearman rho", "frontier_rank_top1_prediction": "fraction",
    "prediction_visible_ratio": "ratio", "prediction_visible_unknown_ratio": "ratio",
    "predictor_free_unknown_mean_p": "probability",
    "frontier_rank_decisions": "decisions",
}


def scored(predictor, suffix: str = "", quick: bool = False) -> dict:
    """The figures of ``predictor`` for every stop rule and uncertainty, named for
    results/benchmarks.json: ``<figure><suffix><variant>`` (:func:`~mapexrl.planning_value.
    variant_suffix`; the bars are the defaults')."""
    pv = PlanningValueConfig(starts_per_map=1, max_decisions=4) if quick else PlanningValueConfig()
    out = {}
    for (rule, unc), figs in planning_value(predictor, pv=pv).items():
        variant = variant_suffix(rule, unc)
        for key, value in figs.items():
            out[key + suffix + variant] = fig(value, UNITS[key],
                                              None if variant else TARGETS.get(key))
    return out


def run(quick: bool = False) -> dict:
    if not (DEFAULT_WEIGHTS / "manifest.json").exists():
        print(f"(no predictor weights in {DEFAULT_WEIGHTS}: planning-value benchmark skipped)")
        return {}
    return scored("ensemble", quick=quick)


def run_held_out(quick: bool = False) -> dict:
    from mapexrl.prediction.held_out import HELD_OUT_ROOT, test_buildings
    missing = [b for b in test_buildings() if not (HELD_OUT_ROOT / b / "manifest.json").exists()]
    if missing:
        print(f"(no held-out ensembles for {', '.join(missing)} in {HELD_OUT_ROOT}: skipped)")
        return {}
    return scored("ensemble_held_out", suffix="_held_out", quick=quick)


def run_ffc(quick: bool = False) -> dict:
    """The building-scale predictor (``weights/predictor_ffc``), suffix ``_ffc``."""
    from mapexrl.prediction.finetune import DEFAULT_FFC_WEIGHTS
    if not (DEFAULT_FFC_WEIGHTS / "manifest.json").exists():
        print(f"(no ensemble in {DEFAULT_FFC_WEIGHTS}: skipped)")
        return {}
    return scored(f"ensemble:{DEFAULT_FFC_WEIGHTS}", suffix="_ffc", quick=quick)


def held_out_scored(root, suffix: str, quick: bool = False) -> dict:
    """:func:`scored` of the building-held-out ensembles under ``root`` (one folder per test
    building), each test map scored with the one that never saw its building."""
    from mapexrl.maps import Map, building_of
    from mapexrl.prediction.ensemble import EnsemblePredictor
    from mapexrl.prediction.held_out import test_buildings
    missing = [b for b in test_buildings() if not (root / b / "manifest.json").exists()]
    if missing:
        print(f"(no held-out ensembles for {', '.join(missing)} in {root}: skipped)")
        return {}
    loaded = {}

    def factory(m: Map):
        b = building_of(m.map_id)
        if b not in loaded:
            loaded[b] = EnsemblePredictor(root / b, device="cpu", threads=2)
        return loaded[b]
    return scored(factory, suffix=suffix, quick=quick)


def run_ffc_held_out(quick: bool = False) -> dict:
    """Its building-held-out members (``weights/predictor_ffc_held_out/<building>``); suffix
    ``_ffc_held_out``."""
    return held_out_scored(FFC_HELD_OUT_ROOT, "_ffc_held_out", quick)


def run_unweighted(quick: bool = False) -> dict:
    """The compact recipe with pos_weight 1 (``weights/predictor_unweighted``), suffix
    ``_unweighted``."""
    from .predictor import UNWEIGHTED_WEIGHTS
    if not (UNWEIGHTED_WEIGHTS / "manifest.json").exists():
        print(f"(no ensemble in {UNWEIGHTED_WEIGHTS}: skipped)")
        return {}
    return scored(f"ensemble:{UNWEIGHTED_WEIGHTS}", suffix="_unweighted", quick=quick)


def run_unweighted_held_out(quick: bool = False) -> dict:
    """The unweighted variant's building-held-out twins
    (``weights/predictor_unweighted_held_out/<building>``); suffix ``_unweighted_held_out``."""
    from .predictor import UNWEIGHTED_HELD_OUT_ROOT
    return held_out_scored(UNWEIGHTED_HELD_OUT_ROOT, "_unweighted_held_out", quick)
