"""Frontiers (SPEC section 3).

A frontier cell is a free cell of the observed map with at least one unknown 8-neighbour
(cells beyond the image border are not unknown). Frontier cells are grouped by
8-connectivity; groups of more than ``min_cells`` cells are kept. The centre of a group is its
cell nearest (Euclidean) to the group mean, ties going to the cell first in raster order, so a
centre is always a frontier cell. Groups are ordered by their first cell in raster order.

Cells of an optional ``keep_out`` mask (the free space outside the building, ``Map.exterior``)
are never frontier cells; they still count as unknown neighbours while unobserved.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .config import FrontierConfig
from .grid import FREE, UNKNOWN, check_mask


@nb.njit(cache=True)
def _frontier_mask(observed, out):
    H, W = observed.shape
    n = 0
    for r in range(H):
        for c in range(W):
            is_f = False
            if observed[r, c] == FREE:
                for dr in (-1, 0, 1):
                    rr = r + dr
                    if rr < 0 or rr >= H:
                        continue
                    for dc in (-1, 0, 1):
                        cc = c + dc
                        if cc < 0 or cc >= W or (dr == 0 and dc == 0):
                            continue
                        if observed[rr, cc] == UNKNOWN:
                            is_f = True
                            break
                    if is_f:
                        break
            out[r, c] = is_f
            if is_f:
                n += 1
    return n


@nb.njit(cache=True)
def _group(mask, n_cells, min_cells, labels):
    """Label 8-connected groups of ``mask`` (raster-order seeds, BFS), drop small ones.

    Writes labels (0 = none, 1..K kept groups) and returns (centres [K, 2], sizes [K]).
    """
    H, W = mask.shape
    queue = np.empty(max(n_cells, 1), dtype=np.int64)
    centres = np.empty((max(n_cells, 1), 2), dtype=np.int64)
    sizes = np.empty(max(n_cells, 1), dtype=np.int64)
    k = 0
    for r0 in range(H):
        for c0 in range(W):
            if not mask[r0, c0] or labels[r0, c0] != 0:
                continue
            # BFS; labels -1 while the group is open, so it can be erased if too small
            head = 0
            tail = 0
            queue[tail] = r0 * W + c0
            tail += 1
            labels[r0, c0] = -1
            sr = 0.0
            sc = 0.0
            while head < tail:
                idx = queue[head]
                head += 1
                r = idx // W
                c = idx % W
                sr += r
                sc += c
                for dr in (-1, 0, 1):
                    rr = r + dr
                    if rr < 0 or rr >= H:
                        continue
                    for dc in (-1, 0, 1):
                        cc = c + dc
                        if cc < 0 or cc >= W:
                            continue
                        if mask[rr, cc] and labels[rr, cc] == 0:
                            labels[rr, cc] = -1
                            queue[tail] = rr * W + cc
                            tail += 1
            if tail > min_cells:
                k += 1
                mr = sr / tail
                mc = sc / tail
                best = -1
                best_d = 1e300
                best_idx = 0
                for j in range(tail):
                    idx = queue[j]
                    labels[idx // W, idx % W] = k
                    d = (idx // W - mr) ** 2 + (idx % W - mc) ** 2
                    if d < best_d or (d == best_d and idx < best_idx):
                        best_d = d
                        best_idx = idx
                        best = j
                centres[k - 1, 0] = best_idx // W
                centres[k - 1, 1] = best_idx % W
                sizes[k - 1] = tail
            else:
                for j in range(tail):
                    idx = queue[j]
                    labels[idx // W, idx % W] = -2  # visited, discarded
    for r in range(H):
        for c in range(W):
            if labels[r, c] < 0:
                labels[r, c] = 0
    return centres[:k].copy(), sizes[:k].copy()


@dataclass(frozen=True)
class Frontiers:
    """Frontier groups of one observed map.

    Attributes:
        centres: int64 [K, 2] ``[row, col]`` of each group's centre cell.
        sizes: int64 [K] cells per group.
        labels: int32 [H, W], 0 = no kept frontier, k = group k-1.
    """

    centres: np.ndarray
    sizes: np.ndarray
    labels: np.ndarray

    def __len__(self) -> int:
        return len(self.centres)


def frontier_mask(observed: np.ndarray, keep_out: np.ndarray | None = None) -> np.ndarray:
    """bool [H, W]: free cells with an unknown 8-neighbour, outside ``keep_out`` (bool [H, W])."""
    out = np.empty(observed.shape, dtype=np.bool_)
    _frontier_mask(observed, out)
    if keep_out is not None:
        out &= ~check_mask(keep_out, observed.shape, "keep_out")
    return out


def find_frontiers(observed: np.ndarray, cfg: FrontierConfig = FrontierConfig(),
                   keep_out: np.ndarray | None = None) -> Frontiers:
    """Frontier groups of ``observed`` (float32, 0 / 0.5 / 1); cells of ``keep_out`` (bool
    [H, W], e.g. ``Map.exterior``) are not frontier cells."""
    if observed.ndim != 2 or observed.dtype != np.float32:
        raise ValueError(f"observed map must be a 2-D float32 array, got {observed.dtype} "
                         f"{observed.shape}")
    mask = frontier_mask(observed, keep_out)
    labels = np.zeros(observed.shape, dtype=np.int32)
    centres, sizes = _group(mask, int(mask.sum()), cfg.min_cells, labels)
    return Frontiers(centres=centres, sizes=sizes, labels=labels)
