"""The paper's predicted-map IoU (SPEC section 5) and coverage.

P = predicted binary occupied map (the predictor's walls, :func:`mapexrl.walls.predicted_walls`:
mean >= its wall threshold, 0.5 by default, thinned to the ridges of the mean under the ``ridge``
rule), G = ground-truth walls, O = observed map.
P_m = P where O is unknown, O's occupancy elsewhere. P_c = P_m without the predicted walls
outside the building (outside = valid_space == 0 and not a wall of G). P_d, G_d = 5x5 square
binary dilations (50 cm) of P_m and G (cells beyond the image border count as empty).

    TP = sum(P_d & G),  FP = sum(P_m & P_c & ~G_d),  FN = sum(~P_d & G),
    IoU = TP / (TP + FP + FN).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .config import MetricConfig
from .grid import OCCUPIED, UNKNOWN
from .walls import check_rule, predicted_walls


@nb.njit(cache=True)
def _dilate(mask, k, out):
    """Square (2k+1)^2 binary dilation via two separable passes; out-of-bounds = False."""
    H, W = mask.shape
    tmp = np.zeros((H, W), dtype=np.bool_)
    for r in range(H):
        run = -1  # column of the last True seen
        for c in range(W + k):
            if c < W and mask[r, c]:
                run = c
            cc = c - k
            if cc >= 0:
                # any True in [cc - k, cc + k]  <=>  last True at or before cc + k is >= cc - k
                tmp[r, cc] = run >= cc - k and run >= 0
    for c in range(W):
        run = -1
        for r in range(H + k):
            if r < H and tmp[r, c]:
                run = r
            rr = r - k
            if rr >= 0:
                out[rr, c] = run >= rr - k and run >= 0


@nb.njit(cache=True)
def _iou_counts(pred_occ, observed, ground_truth, ground_truth_dilated, valid, k):
    H, W = observed.shape
    pm = np.empty((H, W), dtype=np.bool_)
    for r in range(H):
        for c in range(W):
            o = observed[r, c]
            pm[r, c] = pred_occ[r, c] if o == UNKNOWN else o == OCCUPIED
    pd = np.empty((H, W), dtype=np.bool_)
    _dilate(pm, k, pd)
    tp = 0
    fp = 0
    fn = 0
    for r in range(H):
        for c in range(W):
            g = ground_truth[r, c]
            if g:
                if pd[r, c]:
                    tp += 1
                else:
                    fn += 1
            # P_m & P_c: a P_m wall that is inside the building (a room cell or a GT wall)
            elif pm[r, c] and valid[r, c] and not ground_truth_dilated[r, c]:
                fp += 1
    return tp, fp, fn


def dilate(mask: np.ndarray, size: int = 5) -> np.ndarray:
    """Binary dilation of ``mask`` by a ``size`` x ``size`` square (``size`` odd)."""
    if size % 2 != 1:
        raise ValueError(f"dilation size must be odd, got {size}")
    out = np.empty(mask.shape, dtype=np.bool_)
    _dilate(np.ascontiguousarray(mask, dtype=np.bool_), size // 2, out)
    return out


@dataclass(frozen=True)
class IoUResult:
    iou: float
    tp: int
    fp: int
    fn: int


class IoUMetric:
    """The predicted-map IoU of one map; dilates the ground truth once.

    Args:
        ground_truth: bool [H, W] walls.
        valid_space: room labels (> 0 inside a room) or a bool room mask.
        cfg: dilation size and occupancy threshold.
        wall_threshold: the predictor's threshold (``Predictor.wall_threshold``), used unless
            ``cfg.occupied_threshold`` is set: a probability map counts mean >= it as a wall ...
        wall_rule: ... under this rule of :mod:`mapexrl.walls` (``Predictor.wall_rule``).
    """

    def __init__(self, ground_truth: np.ndarray, valid_space: np.ndarray,
                 cfg: MetricConfig = MetricConfig(), wall_threshold: float = 0.5,
                 wall_rule: str = "threshold"):
        if ground_truth.shape != valid_space.shape:
            raise ValueError(f"ground truth {ground_truth.shape} and valid space "
                             f"{valid_space.shape} differ in shape")
        self.cfg = cfg
        self.threshold = float(cfg.occupied_threshold if cfg.occupied_threshold is not None
                               else wall_threshold)
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"wall threshold {self.threshold}: expected a probability in (0, 1)")
        self.rule = check_rule(wall_rule)
        self.ground_truth = np.ascontiguousarray(ground_truth, dtype=np.bool_)
        self.valid = np.ascontiguousarray(valid_space > 0)
        self.ground_truth_dilated = dilate(self.ground_truth, cfg.dilation_cells)
        self.n_walls = int(self.ground_truth.sum())

    def counts(self, predicted: np.ndarray, observed: np.ndarray) -> IoUResult:
        """IoU of ``predicted`` (occupancy probability, or a bool occupied map) against the
        ground truth, given the observed map (float32, 0 / 0.5 / 1)."""
        if predicted.shape != self.ground_truth.shape or observed.shape != predicted.shape:
            raise ValueError(f"predicted {predicted.shape} / observed {observed.shape} do not "
                             f"match the map {self.ground_truth.shape}")
        if predicted.dtype == np.bool_:
            pred_occ = predicted
        else:
            pred_occ = predicted_walls(predicted, self.threshold, self.rule)
        tp, fp, fn = _iou_counts(np.ascontiguousarray(pred_occ),
                                 np.ascontiguousarray(observed, dtype=np.float32),
                                 self.ground_truth, self.ground_truth_dilated, self.valid,
                                 self.cfg.dilation_cells // 2)
        denom = tp + fp + fn
        return IoUResult(iou=tp / denom if denom else 1.0, tp=int(tp), fp=int(fp), fn=int(fn))

    def __call__(self, predicted: np.ndarray, observed: np.ndarray) -> float:
        return self.counts(predicted, observed).iou


def predicted_iou(predicted: np.ndarray, observed: np.ndarray, ground_truth: np.ndarray,
                  valid_space: np.ndarray, cfg: MetricConfig = MetricConfig()) -> float:
    """One-off IoU (the plain cut at ``cfg``'s threshold, else 0.5); use :class:`IoUMetric`
    when scoring the same map repeatedly."""
    return IoUMetric(ground_truth, valid_space, cfg)(predicted, observed)


def coverage(observed: np.ndarray, valid_space: np.ndarray) -> float:
    """|known cells inside rooms| / |room cells|."""
    rooms = valid_space > 0
    n = int(rooms.sum())
    if n == 0:
        raise ValueError("coverage of a map without room cells is undefined")
    return float(((observed != UNKNOWN) & rooms).sum() / n)
