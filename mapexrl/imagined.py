"""The imagined floor plan of a lookahead (issues 14 and 15): a simulator that copies a real
episode's state onto a wall map the robot imagines, and the per-frontier score "cells revealed per
step driven" there. Torch-free; used by the lookahead planners (:mod:`mapexrl.lookahead`), the
planning-value benchmark and MapExRL+'s lookahead features (:mod:`mapexrl.rl.plus_lookahead`).

Imagined maps (``kind``):

- ``predicted``: observed walls plus the unknown cells whose ensemble mean is at least the
  predictor's plain cut (``Predictor.plain_cut``: solid walls, whatever rule the metric
  thins its walls with; the prediction plans);
- ``optimistic``: observed walls only, the unknown taken as free (no prediction);
- ``truth``: the real walls (an upper bound; not available to a robot);
- ``confident``: observed walls plus the unknown cells with mean >= :data:`CONFIDENT_WALL`.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .grid import FREE, OCCUPIED, UNKNOWN
from .lidar import Lidar, ScanResult
from .planners import Planner, best_utility_frontier
from .rl.slots import SLOTS, union_slots
from .simulator import Simulator

KINDS = ("predicted", "optimistic", "truth", "confident")
#: the probe's imagined maps (its default)
PROBE_KINDS = KINDS[:3]
#: the planners' kinds: an imagined map, or ``blend``, the mean of the ``predicted`` and
#: ``optimistic`` scores (the expected cells per step when either world is as likely)
PLANNER_KINDS = KINDS + ("blend",)
#: ``confident``: only the unknown cells with ensemble mean >= this become imagined walls (the
#: committed ensemble's plain cut is 0.35; a stricter one keeps the prediction's blurry guesses out)
CONFIDENT_WALL = 0.6
#: the imagined maps a robot can build (the planning-value benchmark scores these)
LOOKAHEAD_SCORED = ("predicted", "optimistic")


class CachedLidar:
    """A :class:`~mapexrl.lidar.Lidar` whose scans are kept by pose while the wall map stays the
    same object: a scan depends only on the walls and the pose, and the imagined drives to the
    frontiers of one decision share their first cells (about half the scans of a lookahead are
    repeats). A repeated scan applies the kept cells to ``observed`` exactly as the kernel does
    (unknown cells seen free become free, hit cells occupied), so the map, the count of new cells
    and every score are the same bit for bit (tested against the plain LiDAR)."""

    def __init__(self, lidar: Lidar):
        self.lidar = lidar
        self._walls = None
        self._kept: dict[tuple[int, int], ScanResult] = {}
        self.repeats = 0
        """Scans served from the kept ones (diagnostics)."""

    def scan(self, ground_truth: np.ndarray, observed: np.ndarray, pose) -> ScanResult:
        if ground_truth is not self._walls:
            self._walls, self._kept = ground_truth, {}
        key = (int(pose[0]), int(pose[1]))
        kept = self._kept.get(key)
        if kept is None:
            kept = self._kept[key] = self.lidar.scan(ground_truth, observed, pose)
            return kept
        self.repeats += 1
        flat = observed.reshape(-1)
        new_free = kept.free[flat[kept.free] == UNKNOWN]
        n_new = len(new_free) + int((flat[kept.hit] == UNKNOWN).sum())
        flat[new_free] = FREE
        flat[kept.hit] = OCCUPIED
        return ScanResult(kept.free, kept.hit, n_new, kept.shape)


class ImaginedSimulator(Simulator):
    """A simulator on an imagined wall map that copies a real simulator's state: no predictor,
    no IoU (nor its stop); the real simulator's keep-out region (the building's exterior)."""

    def __init__(self, real: Simulator):
        cfg = real.cfg
        super().__init__(real.map, real.predictor, replace(
            cfg, episode=replace(cfg.episode, iou_every_k_steps=0)))
        self.real = real
        self.keep_out = real.keep_out
        self.lidar = CachedLidar(self.lidar)

    def predict(self):
        mean = (self.observed == OCCUPIED).astype(np.float32)
        return mean, np.zeros_like(mean)

    def evaluate_iou(self, mean=None) -> float:
        return 0.0

    def imagine(self, walls: np.ndarray) -> None:
        """Take the wall map ``walls`` (bool, the real map's shape) as the world."""
        self.map = replace(self.real.map, ground_truth=walls)

    def copy_state(self) -> None:
        """Put the real simulator's episode state into this one."""
        r = self.real
        self.observed = r.observed.copy()
        self.pose, self.remaining_budget, self.steps = r.pose, r.remaining_budget, r.steps
        self.decisions, self.distance_m = r.decisions, r.distance_m
        self.failed_goals = set(r.failed_goals)
        self.done, self.end_reason, self.final_iou = False, None, None
        self.log = type(r.log)()


def imagined_walls(sim: Simulator, decision, kind: str) -> np.ndarray:
    """bool [H, W]: the walls of the imagined map ``kind`` (module docstring)."""
    if kind == "truth":
        return sim.map.ground_truth
    walls = sim.observed == OCCUPIED
    if kind in ("predicted", "confident"):
        threshold = sim.predictor.plain_cut if kind == "predicted" else CONFIDENT_WALL
        walls = walls | ((sim.observed == UNKNOWN) & (decision.mean >= threshold))
    elif kind != "optimistic":
        raise ValueError(f"imagined map must be one of {KINDS}, got {kind!r}")
    return walls


def lookahead_scores(isim: ImaginedSimulator, decision, frontiers, horizon: int) -> np.ndarray:
    """float64 [len(frontiers), horizon]: for each frontier, the cells revealed per step driven
    after 1..horizon decisions of "drive there, then the rule" on ``isim``'s imagined map (the
    last value repeats once the imagined episode ends)."""
    out = np.zeros((len(frontiers), horizon))
    for i, k in enumerate(frontiers):
        isim.copy_state()
        known0, steps0 = int((isim.observed != UNKNOWN).sum()), isim.steps
        d, choice = decision, int(k)
        for h in range(horizon):
            if d is None:
                out[i, h:] = out[i, h - 1] if h else 0.0
                break
            isim.drive(d, choice)
            gained = int((isim.observed != UNKNOWN).sum()) - known0
            out[i, h] = gained / max(isim.steps - steps0, 1)
            if h + 1 < horizon:
                d = isim.decide()
                choice = best_utility_frontier(d) if d is not None else None
    return out


class LookaheadPlanner(Planner):
    """At each decision, the No-Pred+ slots' frontiers (the top 10 by utility, the rule's first)
    scored by :func:`lookahead_scores` on the imagined map ``kind`` after ``horizon`` decisions;
    the best one (ties: the rule's). ``kind="predicted"`` reads the prediction."""

    def __init__(self, kind: str = "predicted", horizon: int = 1):
        if kind not in PLANNER_KINDS or horizon < 1:
            raise ValueError(f"kind must be one of {PLANNER_KINDS} and horizon >= 1, got {kind!r}, "
                             f"{horizon}")
        self.kind, self.horizon = kind, horizon
        self.name = f"lookahead_{kind}_{horizon}"
        self.uses_prediction = kind in ("predicted", "confident", "blend")
        self._isim: ImaginedSimulator | None = None

    def choose(self, decision) -> int:
        sim = decision.sim
        if self._isim is None or self._isim.real is not sim:
            self._isim = ImaginedSimulator(sim)
        ks = union_slots(decision, sim.cfg, SLOTS["no_pred_plus"]).index
        ks = ks[ks >= 0]
        score = np.zeros(len(ks))
        worlds = ("predicted", "optimistic") if self.kind == "blend" else (self.kind,)
        for kind in worlds:
            self._isim.imagine(imagined_walls(sim, decision, kind))
            score += lookahead_scores(self._isim, decision, ks, self.horizon)[:, -1] / len(worlds)
        return int(ks[int(np.argmax(score))])
