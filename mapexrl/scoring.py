"""Frontier scores and the top-N selection (SPEC section 6, paper section IV-B).

For a frontier centre f with path length d(f) (metres, from the distance field):

* **utility score**: cast ``n_beams`` beams of ``range_m`` from f on the observed map (unknown is
  transparent, occupied stops a beam) and count the distinct unknown cells they cross;
  divided by d(f), min-max normalised over the frontiers.
* **prediction score**: probabilistic raycast from f on the predicted mean map; an uncertainty
  of the distinct cells the beams visit is summed, divided by d(f), min-max normalised. Which
  uncertainty is ``ScoringConfig.prediction_uncertainty``: ``"total"`` (default, issue 14) the
  total predictive variance p(1 - p) of the ensemble mean p on the cells unknown now
  (:func:`total_variance`; for an ensemble of Bernoulli members it is the mean of the members'
  own variances plus the variance across them), ``"variance"`` (SPEC, the paper) the variance
  across the members only. Where a beam stops is ``ScoringConfig.prediction_stop_rule``:

  - ``"per_cell"`` (default, MapEx's rule, issue 14): at the first cell whose mean is
    >= ``stop_probability`` (0.8), as a LiDAR beam stops at a wall;
  - ``"accumulate"`` (SPEC's form, the rule before issue 14): at the cell where the sum of the
    means of the visited cells reaches ``stop_probability``. With a blurry mean (unknown free
    cells at p ~ 0.23) a beam dies after about 3.4 cells.

  In both the stopping cell is visited (its variance counts), a beam never starts from a centre
  whose mean is >= ``stop_probability``, and a diagonal step between two such cells stops it.
* **MapEx score** (the MapEx baseline): the same raycast's sum of the variance across the
  members (whatever ``prediction_uncertainty`` says, as in MapEx) divided by the *Euclidean*
  distance (metres).

Beams use the geometry of :mod:`mapexrl.lidar` (same stepping, same diagonal-squeeze rule, the
image border ends a beam). Distances below one cell are clamped to one cell. Min-max
normalisation maps a constant score vector to all ones.

**Top-N**: the reachable frontiers inside the robot-centred crop are sorted by prediction score
(descending; ties by Euclidean distance, then index); walking that order a frontier is dropped
when a kept one lies within ``dedup_radius_m`` *and* both its normalised scores are within
``dedup_score_tol`` of it; the first N survivors fill the slots, the rest is zero padding with a
validity mask of False.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .config import PREDICTION_STOP_RULES, PREDICTION_UNCERTAINTIES, ScoringConfig
from .grid import OCCUPIED, UNKNOWN
from .lidar import beam_directions, beam_steps
from .lidar import beam_offset as _beam_offset  # renamed public in lidar; body unchanged


@nb.njit(cache=True)
def _raycast_scores(observed, mean, variance, centres, dr, dc, steps, stop_p, accumulate, stamp,
                    unknown_out, variance_out, visited_out):
    """Per centre: distinct unknown cells visible on ``observed``, and the sums of each field of
    ``variance`` [F, H, W] over (and the number of, all / unknown on ``observed``) the distinct
    cells visited by the probabilistic raycast on ``mean`` (``accumulate``: the
    summed-probability stop, else the per-cell stop)."""
    H, W = observed.shape
    sid = stamp.max()
    for f in range(centres.shape[0]):
        r0 = centres[f, 0]
        c0 = centres[f, 1]
        # --- utility: unknown cells seen on the observed map
        sid += 1
        count = 0
        stamp[r0, c0] = sid
        if observed[r0, c0] == UNKNOWN:
            count += 1
        for k in range(dr.shape[0]):
            pr = r0
            pc = c0
            for i in range(1, steps[k] + 1):
                r = r0 + _beam_offset(i, dr[k])
                c = c0 + _beam_offset(i, dc[k])
                if r < 0 or r >= H or c < 0 or c >= W:
                    break
                if r != pr and c != pc and observed[pr, c] == OCCUPIED and \
                        observed[r, pc] == OCCUPIED:
                    break
                if observed[r, c] == OCCUPIED:
                    break
                if stamp[r, c] != sid:
                    stamp[r, c] = sid
                    if observed[r, c] == UNKNOWN:
                        count += 1
                pr = r
                pc = c
        unknown_out[f] = count
        # --- prediction: variance seen by the probabilistic raycast on the mean map
        sid += 1
        stamp[r0, c0] = sid
        n_fields = variance.shape[0]
        total = np.zeros(n_fields)
        for j in range(n_fields):
            total[j] = variance[j, r0, c0]
        visited = 1
        visited_unknown = 1 if observed[r0, c0] == UNKNOWN else 0
        n_beams = dr.shape[0] if mean[r0, c0] < stop_p else 0
        for k in range(n_beams):
            pr = r0
            pc = c0
            acc = np.float64(mean[r0, c0])
            for i in range(1, steps[k] + 1):
                r = r0 + _beam_offset(i, dr[k])
                c = c0 + _beam_offset(i, dc[k])
                if r < 0 or r >= H or c < 0 or c >= W:
                    break
                if r != pr and c != pc and mean[pr, c] >= stop_p and mean[r, pc] >= stop_p:
                    break
                if stamp[r, c] != sid:
                    stamp[r, c] = sid
                    for j in range(n_fields):
                        total[j] += variance[j, r, c]
                    visited += 1
                    if observed[r, c] == UNKNOWN:
                        visited_unknown += 1
                if accumulate:
                    acc += mean[r, c]
                    if acc >= stop_p:
                        break
                elif mean[r, c] >= stop_p:
                    break
                pr = r
                pc = c
        variance_out[f, :] = total
        visited_out[f, 0] = visited
        visited_out[f, 1] = visited_unknown
    return sid


class FrontierRaycaster:
    """Raycasts from frontier centres; keeps its buffers for one map size."""

    def __init__(self, shape: tuple[int, int], cfg: ScoringConfig = ScoringConfig(),
                 resolution_m: float = 0.1):
        if cfg.prediction_stop_rule not in PREDICTION_STOP_RULES:
            raise ValueError(f"unknown prediction_stop_rule {cfg.prediction_stop_rule!r}; "
                             f"known: {', '.join(PREDICTION_STOP_RULES)}")
        check_uncertainty(cfg.prediction_uncertainty)
        self.shape = shape
        self.cfg = cfg
        self.dr, self.dc = beam_directions(cfg.n_beams)
        self.steps = beam_steps(cfg.n_beams, cfg.range_m / resolution_m)
        self._stamp = np.zeros(shape, dtype=np.int64)

    def visible(self, observed: np.ndarray, mean: np.ndarray, variance: np.ndarray,
                centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(visible unknown cells int64 [K], visible sum of ``variance`` float64 [K], or [K, F]
        for F stacked fields [F, H, W])."""
        unknown, var, _ = self.raycast(observed, mean, variance, centres)
        return unknown, var

    def raycast(self, observed: np.ndarray, mean: np.ndarray, variance: np.ndarray,
                centres: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(visible unknown cells int64 [K], sum of ``variance`` over the visited cells float64
        [K] (or [K, F] when ``variance`` stacks F fields [F, H, W], all summed in one pass),
        distinct cells visited by the probabilistic raycast int64 [K, 2]: all of them, its centre
        included, and those unknown on ``observed``)."""
        centres = np.ascontiguousarray(np.asarray(centres, dtype=np.int64).reshape(-1, 2))
        fields = np.ascontiguousarray(variance, dtype=np.float32)
        stacked = fields.ndim == 3
        fields = fields if stacked else fields[None]
        unknown = np.zeros(len(centres), dtype=np.int64)
        var = np.zeros((len(centres), fields.shape[0]), dtype=np.float64)
        visited = np.zeros((len(centres), 2), dtype=np.int64)
        if len(centres):
            sid = _raycast_scores(observed, np.ascontiguousarray(mean, dtype=np.float32),
                                  fields, centres,
                                  self.dr, self.dc, self.steps, self.cfg.stop_probability,
                                  self.cfg.prediction_stop_rule == "accumulate",
                                  self._stamp, unknown, var, visited)
            if sid > 2 ** 62:
                self._stamp[:] = 0
        return unknown, (var if stacked else var[:, 0]), visited


def total_variance(observed: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """float32 [H, W]: the total predictive variance p(1 - p) of the ensemble mean ``mean`` on
    the cells unknown on ``observed``, 0 on known cells (what ``prediction_uncertainty="total"``
    sums)."""
    p = np.asarray(mean, dtype=np.float32)
    return np.where(observed == UNKNOWN, p * (1.0 - p), np.float32(0.0)).astype(np.float32)


#: the order of :func:`uncertainty_fields`
UNCERTAINTY_FIELDS = ("variance", "total")


def uncertainty_fields(observed: np.ndarray, mean: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """float32 [2, H, W]: the fields one raycast sums for both prediction uncertainties, in the
    order of :data:`UNCERTAINTY_FIELDS` (the members' variance, the total variance)."""
    return np.stack([np.asarray(variance, dtype=np.float32), total_variance(observed, mean)])


def check_uncertainty(name: str) -> str:
    """``name`` if it is a known ``prediction_uncertainty``, else a ValueError naming them."""
    if name not in PREDICTION_UNCERTAINTIES:
        raise ValueError(f"unknown prediction_uncertainty {name!r}; "
                         f"known: {', '.join(PREDICTION_UNCERTAINTIES)}")
    return name


def min_max(x: np.ndarray) -> np.ndarray:
    """(x - min) / (max - min); a constant (or one-element) vector maps to ones."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) == 0:
        return x.copy()
    lo, hi = x.min(), x.max()
    if hi - lo <= 0:
        return np.ones_like(x)
    return (x - lo) / (hi - lo)


@dataclass(frozen=True)
class TopN:
    """The N frontier slots of one decision.

    Attributes:
        index: int64 [N] index into the decision's frontiers, -1 in padded slots.
        valid: bool [N].
    """

    index: np.ndarray
    valid: np.ndarray


def select_top_n(prediction: np.ndarray, utility: np.ndarray, centres: np.ndarray,
                 euclidean_m: np.ndarray, candidate: np.ndarray, resolution_m: float,
                 cfg: ScoringConfig = ScoringConfig()) -> TopN:
    """Top-N selection with de-duplication (module docstring)."""
    idx = np.flatnonzero(candidate)
    order = idx[np.lexsort((idx, euclidean_m[idx], -prediction[idx]))]
    kept: list[int] = []
    radius_cells = cfg.dedup_radius_m / resolution_m
    for i in order:
        dup = False
        for j in kept:
            if (math.dist(centres[i], centres[j]) <= radius_cells
                    and abs(prediction[i] - prediction[j]) < cfg.dedup_score_tol
                    and abs(utility[i] - utility[j]) < cfg.dedup_score_tol):
                dup = True
                break
        if not dup:
            kept.append(int(i))
            if len(kept) == cfg.top_n:
                break
    index = np.full(cfg.top_n, -1, dtype=np.int64)
    index[:len(kept)] = kept
    return TopN(index=index, valid=index >= 0)
