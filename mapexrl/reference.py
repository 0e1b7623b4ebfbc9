"""Slow, obviously correct implementations of the Numba kernels, for tests and benchmarks.

Each function restates its kernel's definition (see the kernel's module docstring) in plain
Python/NumPy/SciPy, with no attempt at speed, and returns the same values.
"""
from __future__ import annotations

import heapq
import math

import numpy as np
from scipy import ndimage

from .grid import FREE, OCCUPIED, UNKNOWN

UNREACHABLE = np.iinfo(np.int32).max


def lidar_scan(ground_truth, observed, pose, dr, dc, steps):
    """Reference of :meth:`mapexrl.lidar.Lidar.scan`: returns (free set, hit set, n_new) and
    updates ``observed`` in place."""
    H, W = ground_truth.shape
    r0, c0 = int(pose[0]), int(pose[1])
    before = observed.copy()
    free, hit = set(), set()

    def see_free(r, c):
        free.add((r, c))
        if observed[r, c] == UNKNOWN:
            observed[r, c] = FREE

    def see_hit(r, c):
        hit.add((r, c))
        observed[r, c] = OCCUPIED

    see_free(r0, c0)
    for k in range(len(dr)):
        prev = (r0, c0)
        for i in range(1, int(steps[k]) + 1):
            r = r0 + math.floor(i * dr[k] + 0.5)
            c = c0 + math.floor(i * dc[k] + 0.5)
            if not (0 <= r < H and 0 <= c < W):
                break
            pr, pc = prev
            if r != pr and c != pc and ground_truth[pr, c] and ground_truth[r, pc]:
                see_hit(pr, c)
                see_hit(r, pc)
                break
            if ground_truth[r, c]:
                see_hit(r, c)
                break
            see_free(r, c)
            prev = (r, c)
    n_new = int(((before == UNKNOWN) & (observed != UNKNOWN)).sum())
    return free, hit, n_new


def frontiers(observed, min_cells=10, keep_out=None):
    """Reference of :func:`mapexrl.frontiers.find_frontiers`: (centres [K, 2], sizes [K], labels)."""
    unknown = observed == UNKNOWN
    near_unknown = ndimage.binary_dilation(unknown, structure=np.ones((3, 3), bool),
                                           border_value=0)
    # a cell is not its own neighbour: a free cell is never unknown, so dilation is exact here
    mask = (observed == FREE) & near_unknown
    if keep_out is not None:
        mask &= ~keep_out
    lab, n = ndimage.label(mask, structure=np.ones((3, 3), int))
    centres, sizes = [], []
    labels = np.zeros(observed.shape, np.int32)
    # scipy numbers components in raster order of their first cell, the order we want
    for j in range(1, n + 1):
        cells = np.argwhere(lab == j)  # raster order
        if len(cells) <= min_cells:
            continue
        mean = cells.mean(axis=0)
        d = ((cells - mean) ** 2).sum(axis=1)
        best = int(np.argmin(d))  # first minimum = first in raster order
        centres.append(cells[best])
        sizes.append(len(cells))
        labels[lab == j] = len(sizes)
    return (np.array(centres, dtype=np.int64).reshape(-1, 2), np.array(sizes, dtype=np.int64),
            labels)


def cost_map(observed, inflation=1, max_cost=10, unknown_cost=10, keep_out=None):
    """Reference of :func:`mapexrl.planning.cost_map`."""
    k = 2 * inflation + 1
    blocked = ndimage.binary_dilation(observed == OCCUPIED, structure=np.ones((k, k), bool))
    free = observed == FREE
    if (~free).any():
        d = ndimage.distance_transform_cdt(free, metric="chessboard")
    else:
        d = np.full(observed.shape, observed.shape[0] + observed.shape[1] + 1)
    out = np.clip(max_cost - d, 1, max_cost).astype(np.int32)
    out[observed == UNKNOWN] = unknown_cost
    out[blocked] = 0
    if keep_out is not None:
        out[keep_out] = 0
    return out


def exterior_free_space(ground_truth, valid_space):
    """Reference of :func:`mapexrl.maps.exterior_free_space`: a breadth-first search from every
    border cell that is neither wall nor room, through 4-neighbours that are neither."""
    H, W = ground_truth.shape
    outside = ~np.asarray(ground_truth, bool) & (np.asarray(valid_space) == 0)
    seen = np.zeros((H, W), bool)
    queue = [(r, c) for r in range(H) for c in range(W)
             if (r in (0, H - 1) or c in (0, W - 1)) and outside[r, c]]
    for r, c in queue:
        seen[r, c] = True
    while queue:
        r, c = queue.pop()
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= rr < H and 0 <= cc < W and outside[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                queue.append((rr, cc))
    return seen


_MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


def neighbours(cost, r, c):
    """Allowed moves from (r, c): yields (rr, cc, weight, length)."""
    H, W = cost.shape
    for dr, dc in _MOVES:
        rr, cc = r + dr, c + dc
        if not (0 <= rr < H and 0 <= cc < W) or cost[rr, cc] == 0:
            continue
        if dr and dc:
            if cost[r, cc] == 0 or cost[rr, c] == 0:
                continue
            yield rr, cc, 7 * int(cost[rr, cc]), math.sqrt(2.0)
        else:
            yield rr, cc, 5 * int(cost[rr, cc]), 1.0


def distance_field(cost, start):
    """Reference of :func:`mapexrl.planning.distance_field`: Dijkstra with a binary heap.
    Returns the cost array (int64, UNREACHABLE where no path)."""
    H, W = cost.shape
    dist = np.full((H, W), UNREACHABLE, dtype=np.int64)
    r0, c0 = int(start[0]), int(start[1])
    dist[r0, c0] = 0
    heap = [(0, r0, c0)]
    while heap:
        d, r, c = heapq.heappop(heap)
        if d != dist[r, c]:
            continue
        for rr, cc, w, _ in neighbours(cost, r, c):
            if d + w < dist[rr, cc]:
                dist[rr, cc] = d + w
                heapq.heappush(heap, (d + w, rr, cc))
    return dist


def path_cost(cost, cells):
    """Cost of a path of cells under the motion model; raises AssertionError on an illegal move."""
    total = 0
    for (r, c), (rr, cc) in zip(cells[:-1], cells[1:]):
        moves = {(a, b): w for a, b, w, _ in neighbours(cost, int(r), int(c))}
        assert (int(rr), int(cc)) in moves, f"illegal move {(r, c)} -> {(rr, cc)}"
        total += moves[(int(rr), int(cc))]
    return total


def iou(predicted_occupied, observed, ground_truth, valid_space, size=5):
    """Reference of :class:`mapexrl.metrics.IoUMetric`, written as SPEC section 5 reads."""
    P = np.asarray(predicted_occupied, bool)
    G = np.asarray(ground_truth, bool)
    unknown = observed == UNKNOWN
    P_m = np.where(unknown, P, observed == OCCUPIED)
    outside = (np.asarray(valid_space) == 0) & ~G
    P_c = P_m & ~outside
    se = np.ones((size, size), bool)
    P_d = ndimage.binary_dilation(P_m, structure=se)
    G_d = ndimage.binary_dilation(G, structure=se)
    TP = int(np.sum(P_d & G))
    FP = int(np.sum(P_m & P_c & ~G_d))
    FN = int(np.sum(~P_d & G))
    return TP / (TP + FP + FN) if TP + FP + FN else 1.0, TP, FP, FN


def _beam_cells(shape, r0, c0, dr, dc, steps):
    """Cells of each beam in order (without the origin), stopping at the image border."""
    H, W = shape
    for k in range(len(dr)):
        cells = []
        for i in range(1, int(steps[k]) + 1):
            r = r0 + math.floor(i * dr[k] + 0.5)
            c = c0 + math.floor(i * dc[k] + 0.5)
            if not (0 <= r < H and 0 <= c < W):
                break
            cells.append((r, c))
        yield cells


def visible_unknown(observed, centre, dr, dc, steps):
    """Reference of the utility raycast: distinct unknown cells seen from ``centre``."""
    r0, c0 = int(centre[0]), int(centre[1])
    occ = observed == OCCUPIED
    seen = {(r0, c0)}
    for cells in _beam_cells(observed.shape, r0, c0, dr, dc, steps):
        prev = (r0, c0)
        for r, c in cells:
            pr, pc = prev
            if r != pr and c != pc and occ[pr, c] and occ[r, pc]:
                break
            if occ[r, c]:
                break
            seen.add((r, c))
            prev = (r, c)
    return sum(1 for (r, c) in seen if observed[r, c] == UNKNOWN)


def prediction_raycast(mean, centre, dr, dc, steps, stop_p=0.8, rule="per_cell"):
    """Reference of the probabilistic raycast: the set of distinct cells its beams visit.

    ``rule="per_cell"``: a beam stops at the first cell with mean >= ``stop_p`` (that cell
    visited); ``"accumulate"``: at the cell where the summed mean of the cells visited so far,
    the centre's included, reaches ``stop_p``."""
    r0, c0 = int(centre[0]), int(centre[1])
    seen = {(r0, c0)}
    if mean[r0, c0] >= stop_p:
        return seen
    for cells in _beam_cells(mean.shape, r0, c0, dr, dc, steps):
        prev = (r0, c0)
        acc = float(mean[r0, c0])
        for r, c in cells:
            pr, pc = prev
            if r != pr and c != pc and mean[pr, c] >= stop_p and mean[r, pc] >= stop_p:
                break
            seen.add((r, c))
            acc += float(mean[r, c])
            if (acc if rule == "accumulate" else float(mean[r, c])) >= stop_p:
                break
            prev = (r, c)
    return seen


def visible_variance(mean, variance, centre, dr, dc, steps, stop_p=0.8, rule="per_cell"):
    """Reference of the prediction score's raycast: variance summed over the distinct cells
    visited (:func:`prediction_raycast`)."""
    return sum(float(variance[r, c])
               for (r, c) in prediction_raycast(mean, centre, dr, dc, steps, stop_p, rule))


def robot_image(grid, pose, crop, resize=256, pad=0.5):
    """Reference of :func:`mapexrl.observation.robot_image`, written the other way round: every
    cell of the ``crop`` x ``crop`` window centred on the robot (``pad`` outside the map) sends
    its value to the resized pixel its centre falls in (``floor((r + 0.5) / scale)``), each
    pixel keeps the maximum, then a 2 x 2 max-pool and the uint8 scale."""
    grid = np.asarray(grid, dtype=np.float32)
    H, W = grid.shape
    r0, c0 = int(pose[0]), int(pose[1])
    rows = np.arange(r0 - crop // 2, r0 - crop // 2 + crop)
    cols = np.arange(c0 - crop // 2, c0 - crop // 2 + crop)
    window = np.full((crop, crop), pad, dtype=np.float32)
    ri, ci = (rows >= 0) & (rows < H), (cols >= 0) & (cols < W)
    window[np.ix_(ri, ci)] = grid[np.ix_(rows[ri], cols[ci])]
    scale = crop / resize
    pr = np.floor((np.arange(crop) + 0.5) / scale).astype(int)
    big = np.zeros((resize, resize), dtype=np.float32)  # values are >= 0
    np.maximum.at(big, (pr[:, None], pr[None, :]), window)
    pooled = big.reshape(resize // 2, 2, resize // 2, 2).max(axis=(1, 3))
    return (np.clip(pooled, 0, 1) * 255.0 + 0.5).astype(np.uint8)[None]
