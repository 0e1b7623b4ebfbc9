"""Planners and predictors by name: the one module that parses a method or predictor name.

It sits above every implementation and builds them; nothing below it imports it (the layering
contracts of ``pyproject.toml`` hold that). The learned kinds (the ensemble, the trained
policies) are imported when first asked for, so that naming a rule planner does not load torch.

Methods (``evaluate --methods``):

| name | what |
|---|---|
| a key of :data:`mapexrl.planners.RULES` | a rule planner (``nearest``, ``random``, ``mapex``, ``utility_greedy``, ...) |
| ``lookahead_<kind>_<H>`` | the lookahead rule (:class:`mapexrl.imagined.LookaheadPlanner`): ``kind`` one of ``optimistic``, ``predicted``, ``truth``, ``confident``, ``blend``; horizon ``H`` >= 1 (Table II: ``lookahead_optimistic_1``, ``lookahead_predicted_1``) |
| ``mapexrl``, ``no_pred``, ``motion_primitive``, ``mapexrl_plus``, ``no_pred_plus``, ``mapexrl_plus_lookahead``, ``no_pred_plus_lookahead`` | a trained policy (:mod:`mapexrl.rl.agents`), from ``weights/policies`` or ``--policy-dir`` |
| ``package.module:ClassName`` | a :class:`~mapexrl.planners.Planner` subclass of your own |

Predictors (``evaluate --predictor``):

| name | what |
|---|---|
| ``observed`` | no prediction: unknown taken as free |
| ``test_double`` | a seeded smooth variance field (tests, benchmarks) |
| ``oracle`` | the ground-truth walls |
| ``ensemble`` | the committed learned ensemble (``weights/predictor``) |
| ``ensemble:DIR`` | the ensemble of another weights folder |
| ``ensemble_held_out`` | for each map, the ensemble trained without its building |
| ``ensemble_held_out:ROOT`` | the same from the folders ``ROOT/<building>`` (another recipe's twins) |
| ``package.module:ClassName`` | a :class:`~mapexrl.predictors.Predictor` subclass of your own (constructed with no argument) |
"""
from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from . import artifacts
from .config import REPO_ROOT
from .imagined import PLANNER_KINDS, LookaheadPlanner
from .maps import Map, building_of
from .planners import RULES, Planner
from .predictors import FixedPredictor, ObservedOnlyPredictor, Predictor, fixed_test_double

# --- predictors -----------------------------------------------------------------------------
#: predictors built from the map alone (no weights)
SIMPLE_PREDICTORS: dict[str, Callable[[Map], Predictor]] = {
    "observed": lambda m: ObservedOnlyPredictor(),
    "test_double": lambda m: fixed_test_double(m),
    "oracle": lambda m: FixedPredictor.oracle(m.ground_truth),
}
#: every predictor name (besides ``ensemble:DIR`` and ``package.module:ClassName``)
PREDICTORS = (*SIMPLE_PREDICTORS, "ensemble", "ensemble_held_out")


@dataclass(frozen=True)
class PredictorName:
    """A parsed predictor name."""

    text: str
    kind: str
    """``"simple"``, ``"ensemble"``, ``"ensemble_held_out"`` or ``"custom"``."""
    weights_dir: Path | None = None
    """The ensemble's weights folder (kind ``"ensemble"``)."""

    @property
    def learned(self) -> bool:
        """Whether it runs a torch network (set torch's threads before building it)."""
        return self.kind in ("ensemble", "ensemble_held_out")

    def weights_dir_for(self, map_id: str | None) -> Path | None:
        """The weights folder whose ensemble predicts on ``map_id`` (None: no weights)."""
        if self.kind == "ensemble_held_out":
            building = str(building_of(map_id) if map_id else None)
            return (self.weights_dir / building if self.weights_dir is not None
                    else artifacts.held_out_dir(building))
        return self.weights_dir


def parse_predictor(name: str) -> PredictorName:
    """Parse a predictor name (module docstring); ValueError naming the known ones."""
    if name in SIMPLE_PREDICTORS:
        return PredictorName(name, "simple")
    if name == "ensemble":
        return PredictorName(name, "ensemble", artifacts.PREDICTOR_WEIGHTS)
    if name.startswith("ensemble:"):
        return PredictorName(name, "ensemble", Path(name.partition(":")[2]))
    if name == "ensemble_held_out":
        return PredictorName(name, "ensemble_held_out")
    if name.startswith("ensemble_held_out:"):
        return PredictorName(name, "ensemble_held_out", Path(name.partition(":")[2]))
    if ":" in name:
        return PredictorName(name, "custom")
    raise ValueError(f"unknown predictor {name!r}; known: {', '.join(sorted(PREDICTORS))}, "
                     f"ensemble:DIR, ensemble_held_out:ROOT (or package.module:ClassName)")


_ENSEMBLES: dict = {}


def ensemble(weights_dir: str | Path | None = None) -> Predictor:
    """The learned ensemble of ``weights_dir`` (default: the committed ``weights/predictor``),
    loaded once per process and shared by every map."""
    from .prediction.ensemble import EnsemblePredictor, default_precision  # torch: when asked for
    folder = str(weights_dir or artifacts.PREDICTOR_WEIGHTS)
    key = (folder, default_precision())
    if key not in _ENSEMBLES:
        _ENSEMBLES[key] = EnsemblePredictor(folder)
        path = Path(folder).resolve()
        if path != Path(artifacts.PREDICTOR_WEIGHTS).resolve():  # named as its spec (sessions)
            _ENSEMBLES[key].name = "ensemble:" + str(
                path.relative_to(REPO_ROOT) if path.is_relative_to(REPO_ROOT) else path)
    return _ENSEMBLES[key]


def held_out_ensemble(m: Map, root: str | Path | None = None) -> Predictor:
    """For map ``m``, the ensemble trained without any floor of its building: that of
    ``root/<building>`` (default: the committed ones, ``weights/predictor_held_out``); a clear
    error when the map has no building or its ensemble has not been trained."""
    building = building_of(m.map_id)
    if building is None:
        raise ValueError(f"map {m.map_id} is not a KTH map of a known building: it has no "
                         f"building-held-out ensemble (use the predictor 'ensemble')")
    folder = Path(root) / building if root is not None else artifacts.held_out_dir(building)
    if not (folder / "manifest.json").exists():
        how = (f"python -m mapexrl.prediction.held_out --building {building} --train"
               if root is None else f"python -m mapexrl.prediction.held_out --building "
               f"{building} --train --held-out-root {root} (or mapexrl.prediction.finetune "
               f"--held-out-building {building} --out {folder})")
        raise FileNotFoundError(f"{folder}: no building-held-out ensemble for map {m.map_id} "
                                f"(building {building}); train it with {how}")
    return ensemble(folder)


def held_out_factory(root: str | Path | None = None) -> Callable[[Map], Predictor]:
    """``map -> predictor``: :func:`held_out_ensemble` of each map (from ``root``)."""
    return lambda m: held_out_ensemble(m, root)


def make_predictor(name: str, m: Map) -> Predictor:
    """The predictor called ``name`` (module docstring) for map ``m``."""
    p = parse_predictor(name)
    if p.kind == "simple":
        return SIMPLE_PREDICTORS[name](m)
    if p.kind == "ensemble":
        return ensemble(p.weights_dir)
    if p.kind == "ensemble_held_out":
        return held_out_ensemble(m, p.weights_dir)
    return _user_class(name, Predictor, "predictor")()


def predictor_factory(name: str) -> Callable[[Map], Predictor]:
    """``map -> predictor`` for a name, checked now (what the environments take)."""
    parse_predictor(name)
    return lambda m: make_predictor(name, m)


# --- planners -------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainedPolicy:
    """A trained method: its agent class in :mod:`mapexrl.rl.agents` and its weights."""

    agent: str
    """Class name in :mod:`mapexrl.rl.agents`."""
    algorithm: str
    """``"sac"`` or ``"ppo"`` (SB3), ``"plus"`` (:mod:`mapexrl.rl.plus`)."""


#: the trained methods by name (their weights: ``<policy_dir>/<name>/policy.pt``)
TRAINED: dict[str, TrainedPolicy] = {
    "mapexrl": TrainedPolicy("SACFrontierPlanner", "sac"),
    "no_pred": TrainedPolicy("NoPredPlanner", "sac"),
    "motion_primitive": TrainedPolicy("MotionPrimitivePolicy", "ppo"),
    # the successors of issue 15 (mapexrl.rl.plus; docs/deviations.md, "MapExRL+")
    "mapexrl_plus": TrainedPolicy("MapExRLPlusPlanner", "plus"),
    "no_pred_plus": TrainedPolicy("NoPredPlusPlanner", "plus"),
    # with lookahead features (mapexrl.rl.plus_lookahead; docs/deviations.md)
    "mapexrl_plus_lookahead": TrainedPolicy("MapExRLPlusLookaheadPlanner", "plus"),
    "no_pred_plus_lookahead": TrainedPolicy("NoPredPlusLookaheadPlanner", "plus"),
}
#: the lookahead rules of Table II (any ``lookahead_<kind>_<H>`` is a method: :func:`lookahead_method`)
LOOKAHEAD_METHODS = ("lookahead_optimistic_1", "lookahead_predicted_1")
#: every method name (besides ``package.module:ClassName`` and other lookahead kinds/horizons)
METHODS = (*RULES, *LOOKAHEAD_METHODS, *TRAINED)
_LOOKAHEAD = re.compile(r"lookahead_([a-z]+)_([0-9]+)")


def lookahead_method(name: str) -> tuple[str, int] | None:
    """``(kind, horizon)`` of a lookahead rule's name ``lookahead_<kind>_<H>``; None for a name
    of another form; ValueError for an unknown kind or a horizon below 1."""
    match = _LOOKAHEAD.fullmatch(name)
    if match is None:
        return None
    kind, horizon = match.group(1), int(match.group(2))
    if kind not in PLANNER_KINDS or horizon < 1:
        raise ValueError(f"method {name!r}: a lookahead rule is lookahead_<kind>_<H> with kind one "
                         f"of {', '.join(PLANNER_KINDS)} and H >= 1")
    return kind, horizon


def _user_class(name: str, base: type, what: str) -> type:
    module, _, attr = name.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot load {what} {name!r}: {exc}") from None
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ValueError(f"{name!r} is not a {base.__module__}.{base.__name__} subclass")
    return cls


def check_method(name: str) -> None:
    """ValueError unless ``name`` is a method (a user's class is imported to check it)."""
    if name in RULES or name in TRAINED or lookahead_method(name):
        return
    if ":" in name:
        _user_class(name, Planner, "planner")
        return
    raise ValueError(f"unknown method {name!r}; known: {', '.join(sorted(METHODS))} "
                     f"(or package.module:ClassName)")


def missing_policy(name: str, policy_dir=None) -> Path | None:
    """For a trained method whose weights file is absent, that file's path; None otherwise."""
    if name not in TRAINED:
        return None
    path = artifacts.policy_path(name, policy_dir)
    return None if path.exists() else path


def make_planner(name: str, policy_dir=None) -> Planner:
    """The method called ``name`` (module docstring). ``policy_dir``: a folder of trained
    policies (``<dir>/<variant>/policy.pt``) instead of the committed ones (e.g. the quick
    profile's)."""
    check_method(name)
    if name in RULES:
        return RULES[name]()
    if (lookahead := lookahead_method(name)) is not None:
        return LookaheadPlanner(*lookahead)
    if name in TRAINED:
        from .rl import agents  # torch and SB3: loaded only when a trained method is asked for
        return getattr(agents, TRAINED[name].agent)(artifacts.policy_path(name, policy_dir))
    return _user_class(name, Planner, "planner")()


# --- what an episode depends on -------------------------------------------------------------
def weights_tags(method: str, predictor: str, policy_dir=None, map_id: str | None = None) -> dict:
    """Content hashes of the weights an episode depends on: the trained policy (for a trained
    method) and the ensemble (for an ensemble predictor; the map's own for
    ``ensemble_held_out``). Stored in each row; a finished episode whose weights changed since
    is run again."""
    tags = {"policy_sha": "", "predictor_sha": ""}
    if method in TRAINED:
        tags["policy_sha"] = artifacts.content_sha([artifacts.policy_path(method, policy_dir)])
    folder = parse_predictor(predictor).weights_dir_for(map_id)
    if folder is not None:
        tags["predictor_sha"] = artifacts.content_sha(artifacts.ensemble_files(folder))
    return tags


def predictor_precision(predictor: str) -> str:
    """The inference precision (``"fp32"`` / ``"bf16"``) of the learned predictor ``predictor``
    as this process builds it (``$MAPEXRL_PREDICTOR_PRECISION``, else fp32); ``""`` for a
    predictor without weights or of your own. Stored in each row; a finished episode of another
    precision is run again."""
    if not parse_predictor(predictor).learned:
        return ""
    from .prediction.ensemble import default_device, resolve_precision  # torch
    return resolve_precision(None, default_device())


def uses_torch(method: str, predictor: str) -> bool:
    """Whether an episode of ``method`` with ``predictor`` runs torch networks."""
    return method in TRAINED or parse_predictor(predictor).learned
