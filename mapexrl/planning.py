"""Planning on the observed map (SPEC section 2): cost map, A*, one-pass distance field, path follower.

Cost map (int32 [H, W]; 0 = impassable):
    * observed walls dilated by a (2k+1)^2 square (k = ``inflation_cells``, 3x3 by default): 0;
    * unknown cells: ``unknown_cost`` (traversable, at a high cost);
    * free cells: clip(max_cell_cost - d, 1, max_cell_cost), d = chessboard distance (cells) to
      the nearest non-free cell, so free cells near walls or unknown space cost more (MapEx).

Cells of an optional ``keep_out`` mask (bool [H, W]; the free space outside the building,
``Map.exterior``) are impassable whatever the observed map says (issue 14): the robot stays in
the building. They are not inflated and do not change the free-cell costs.

Motion graph: 8-connected. Entering cell v from an 8-neighbour costs cost[v] * 5 for a
horizontal/vertical move and cost[v] * 7 for a diagonal one (7/5 = 1.4 ~ sqrt 2, integer so that
the distance field is an exact bucket-queue Dijkstra and ties are deterministic). A diagonal move
is allowed only when both cells it cuts past are passable (no corner cutting). The image border
is impassable. The start cell is always expanded, even inside the inflation zone, so a robot
that has just seen a wall next to it can still leave.

Path *lengths* are geometric: 1 cell per straight move, sqrt(2) per diagonal move, along the
minimum-cost path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .config import PlanningConfig
from .grid import FREE, OCCUPIED, UNKNOWN, check_cell, check_mask

STRAIGHT_WEIGHT = 5
DIAGONAL_WEIGHT = 7
UNREACHABLE = np.iinfo(np.int32).max
UNREACHABLE32 = np.int32(UNREACHABLE)
SQRT2 = math.sqrt(2.0)

# neighbour order: 4 straight then 4 diagonal
_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)


@nb.njit(cache=True)
def _cost_map(observed, inflation, max_cost, unknown_cost, out):
    H, W = observed.shape
    # 1. inflation of observed walls: separable max filter of the occupied mask
    occ = np.zeros((H, W), dtype=np.bool_)
    for r in range(H):
        for c in range(W):
            if observed[r, c] == OCCUPIED:
                lo = max(c - inflation, 0)
                hi = min(c + inflation, W - 1)
                for cc in range(lo, hi + 1):
                    occ[r, cc] = True
    blocked = np.zeros((H, W), dtype=np.bool_)
    for r in range(H):
        for c in range(W):
            if occ[r, c]:
                lo = max(r - inflation, 0)
                hi = min(r + inflation, H - 1)
                for rr in range(lo, hi + 1):
                    blocked[rr, c] = True
    # 2. chessboard distance of free cells to the nearest non-free cell (two-pass chamfer)
    big = H + W + 1
    d = np.empty((H, W), dtype=np.int64)
    for r in range(H):
        for c in range(W):
            d[r, c] = big if observed[r, c] == FREE else 0
    for r in range(H):
        for c in range(W):
            if d[r, c] == 0:
                continue
            v = d[r, c]
            if r > 0:
                v = min(v, d[r - 1, c] + 1)
                if c > 0:
                    v = min(v, d[r - 1, c - 1] + 1)
                if c < W - 1:
                    v = min(v, d[r - 1, c + 1] + 1)
            if c > 0:
                v = min(v, d[r, c - 1] + 1)
            d[r, c] = v
    for r in range(H - 1, -1, -1):
        for c in range(W - 1, -1, -1):
            if d[r, c] == 0:
                continue
            v = d[r, c]
            if r < H - 1:
                v = min(v, d[r + 1, c] + 1)
                if c > 0:
                    v = min(v, d[r + 1, c - 1] + 1)
                if c < W - 1:
                    v = min(v, d[r + 1, c + 1] + 1)
            if c < W - 1:
                v = min(v, d[r, c + 1] + 1)
            d[r, c] = v
    # 3. costs
    for r in range(H):
        for c in range(W):
            if blocked[r, c]:
                out[r, c] = 0
            elif observed[r, c] == UNKNOWN:
                out[r, c] = unknown_cost
            else:
                out[r, c] = min(max(max_cost - d[r, c], 1), max_cost)


@nb.njit(cache=True, inline="always")
def _edge(cost, r, c, k, H, W):
    """Weight of the move from (r, c) along neighbour k, 0 when the move is not allowed."""
    rr = r + _DR[k]
    cc = c + _DC[k]
    if rr < 0 or rr >= H or cc < 0 or cc >= W:
        return 0
    cv = cost[rr, cc]
    if cv == 0:
        return 0
    if k < 4:
        return cv * 5
    if cost[r, cc] == 0 or cost[rr, c] == 0:
        return 0
    return cv * 7


@nb.njit(cache=True)
def _bucket_queue(cost, extra):
    """Empty bucket ring for integer weights <= 7 * max cost (+ ``extra`` buckets) and the entry
    pool: a cell's key improves at most once per neighbour settled, so 8 entries per cell bound
    the pool (np.empty only reserves; the pages touched are ~1.2 n entries)."""
    n = cost.shape[0]
    wmax = 0
    for i in range(n):
        if cost[i] > wmax:
            wmax = cost[i]
    nb_buckets = 7 * wmax + 1 + extra
    head = np.full(nb_buckets, -1, dtype=np.int32)
    pool_node = np.empty(8 * n + 1, dtype=np.int32)
    pool_next = np.empty(8 * n + 1, dtype=np.int32)
    return nb_buckets, head, pool_node, pool_next


@nb.njit(cache=True)
def _distance_field(cost, W, s, dist, length, parent):
    """Exact Dijkstra with a bucket queue over a cost map framed by impassable cells.

    ``cost`` is the flat (H+2)*(W+2) padded cost map (``W`` its row stride) whose border is 0,
    so no neighbour test needs a bounds check; ``s`` the flat start index. Weights are at most
    7 * max cost, so a ring of that many + 1 buckets holds every pending distance.
    """
    nb_buckets, head, pool_node, pool_next = _bucket_queue(cost, 0)
    dist[:] = UNREACHABLE32
    length[:] = np.inf
    parent[:] = -1
    dist[s] = 0
    length[s] = 0.0
    pool_node[0] = s
    pool_next[0] = -1
    head[0] = 0
    used = 1
    pending = 1
    cur = 0
    b = 0
    offs = _DR * W + _DC
    while pending > 0:
        e = head[b]
        if e == -1:
            cur += 1
            b += 1
            if b == nb_buckets:
                b = 0
            continue
        head[b] = pool_next[e]
        pending -= 1
        u = pool_node[e]
        if dist[u] != cur:
            continue  # stale entry
        lu = length[u]
        for k in range(8):
            v = u + offs[k]
            cv = cost[v]
            if cv == 0:
                continue
            if k < 4:
                w = cv * STRAIGHT_WEIGHT
                step = 1.0
            else:
                if cost[u + _DC[k]] == 0 or cost[u + _DR[k] * W] == 0:
                    continue
                w = cv * DIAGONAL_WEIGHT
                step = SQRT2
            nd = cur + w
            if nd < dist[v]:
                dist[v] = nd
                length[v] = lu + step
                parent[v] = u
                bb = b + w
                if bb >= nb_buckets:
                    bb -= nb_buckets
                pool_node[used] = v
                pool_next[used] = head[bb]
                head[bb] = used
                used += 1
                pending += 1


@nb.njit(cache=True)
def _astar(cost, W, s, t, g, parent):
    """A* on the framed flat cost map (see :func:`_distance_field`) with the octile heuristic
    h = 5 * (max - min) + 7 * min of |drow|, |dcol| (consistent for weights >= 5 / 7).

    With integer weights and a consistent heuristic f never decreases along the pops, so a
    ring of 7 * max cost + 8 buckets is an exact priority queue. Returns the cost of the path
    (:data:`UNREACHABLE` if none); ``parent`` then holds it.
    """
    nb_buckets, head, pool_node, pool_next = _bucket_queue(cost, 7)
    g[:] = UNREACHABLE32
    tr = t // W
    tc = t - tr * W
    sr = s // W
    sc = s - sr * W
    dr0 = abs(tr - sr)
    dc0 = abs(tc - sc)
    f0 = 5 * (max(dr0, dc0) - min(dr0, dc0)) + 7 * min(dr0, dc0)
    g[s] = 0
    parent[s] = -1
    pool_node[0] = s
    pool_next[0] = -1
    b = f0 % nb_buckets
    head[b] = 0
    used = 1
    pending = 1
    cur = f0
    offs = _DR * W + _DC
    while pending > 0:
        e = head[b]
        if e == -1:
            cur += 1
            b += 1
            if b == nb_buckets:
                b = 0
            continue
        head[b] = pool_next[e]
        pending -= 1
        u = pool_node[e]
        gu = g[u]
        ur = u // W
        uc = u - ur * W
        dr = abs(tr - ur)
        dc = abs(tc - uc)
        if gu + 5 * (max(dr, dc) - min(dr, dc)) + 7 * min(dr, dc) != cur:
            continue  # stale entry
        if u == t:
            return gu
        for k in range(8):
            v = u + offs[k]
            cv = cost[v]
            if cv == 0:
                continue
            if k < 4:
                w = cv * STRAIGHT_WEIGHT
            else:
                if cost[u + _DC[k]] == 0 or cost[u + _DR[k] * W] == 0:
                    continue
                w = cv * DIAGONAL_WEIGHT
            nd = gu + w
            if nd < g[v]:
                g[v] = nd
                parent[v] = u
                vr = ur + _DR[k]
                vc = uc + _DC[k]
                dr = abs(tr - vr)
                dc = abs(tc - vc)
                f = nd + 5 * (max(dr, dc) - min(dr, dc)) + 7 * min(dr, dc)
                bb = b + (f - cur)
                if bb >= nb_buckets:
                    bb -= nb_buckets
                pool_node[used] = v
                pool_next[used] = head[bb]
                head[bb] = used
                used += 1
                pending += 1
    return UNREACHABLE


def _frame(cost: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """The cost map inside a one-cell frame of impassable cells, start cell made passable."""
    H, W = cost.shape
    framed = np.zeros((H + 2, W + 2), dtype=np.int32)
    framed[1:-1, 1:-1] = cost
    r, c = start
    framed[r + 1, c + 1] = max(int(framed[r + 1, c + 1]), 1)  # the start is always expanded
    return framed


def _unframe_path(parent: np.ndarray, Wp: int, start_flat: int, goal_flat: int) -> np.ndarray:
    flat = [goal_flat]
    while flat[-1] != start_flat:
        flat.append(int(parent[flat[-1]]))
    flat.reverse()
    idx = np.array(flat, dtype=np.int64)
    return np.stack([idx // Wp - 1, idx % Wp - 1], axis=1)


def cost_map(observed: np.ndarray, cfg: PlanningConfig = PlanningConfig(),
             keep_out: np.ndarray | None = None) -> np.ndarray:
    """int32 [H, W] cost map of ``observed`` (float32, 0 / 0.5 / 1); 0 = impassable, which the
    cells of ``keep_out`` (bool [H, W]) always are."""
    if observed.ndim != 2 or observed.dtype != np.float32:
        raise ValueError(f"observed map must be a 2-D float32 array, got {observed.dtype} "
                         f"{observed.shape}")
    out = np.empty(observed.shape, dtype=np.int32)
    _cost_map(observed, cfg.inflation_cells, cfg.max_cell_cost, cfg.unknown_cost, out)
    if keep_out is not None:
        out[check_mask(keep_out, observed.shape, "keep_out")] = 0
    return out


@dataclass(frozen=True)
class DistanceField:
    """Minimum-cost paths from one start cell to every cell.

    Attributes:
        start: ``(row, col)``.
        cost: int32 [H, W] path cost, :data:`UNREACHABLE` where no path exists.
        length: float64 [H, W] geometric length (cells) of that path, inf where unreachable.
        parent: int32 [H + 2, W + 2] previous cell on each path as a flat index of the map framed
            by one cell on each side (-1 at the start and where unreachable); use :meth:`path_to`.
    """

    start: tuple[int, int]
    cost: np.ndarray
    length: np.ndarray
    parent: np.ndarray

    def reachable(self, cells: np.ndarray) -> np.ndarray:
        """bool [K] for int [K, 2] ``[row, col]`` cells."""
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        return self.cost[cells[:, 0], cells[:, 1]] != UNREACHABLE

    def path_lengths(self, cells: np.ndarray) -> np.ndarray:
        """float64 [K] path lengths in cells (inf when unreachable)."""
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        return self.length[cells[:, 0], cells[:, 1]]

    def path_to(self, cell) -> np.ndarray | None:
        """int64 [L, 2] cells from the start to ``cell`` (both included), None if unreachable."""
        r, c = check_cell(self.cost.shape, cell, "goal")
        if self.cost[r, c] == UNREACHABLE:
            return None
        Wp = self.parent.shape[1]
        return _unframe_path(self.parent.reshape(-1), Wp, (self.start[0] + 1) * Wp + self.start[1] + 1,
                             (r + 1) * Wp + c + 1)


def distance_field(cost: np.ndarray, start) -> DistanceField:
    """One Dijkstra pass from ``start`` over the cost map: cost, length and path to every cell."""
    r, c = check_cell(cost.shape, start, "start")
    H, W = cost.shape
    framed = _frame(cost, (r, c))
    s = (r + 1) * (W + 2) + c + 1
    n = framed.size
    dist = np.empty(n, dtype=np.int32)
    length = np.empty(n, dtype=np.float64)
    parent = np.empty(n, dtype=np.int32)
    _distance_field(framed.reshape(-1), W + 2, s, dist, length, parent)
    inner = (slice(1, -1), slice(1, -1))
    return DistanceField(start=(r, c), cost=dist.reshape(H + 2, W + 2)[inner],
                         length=length.reshape(H + 2, W + 2)[inner],
                         parent=parent.reshape(H + 2, W + 2))


@dataclass(frozen=True)
class Path:
    """An A* path: cells int64 [L, 2] from start to goal (both included), its cost and length."""

    cells: np.ndarray
    cost: int
    length_cells: float


def astar(cost: np.ndarray, start, goal) -> Path | None:
    """Minimum-cost 8-connected path from ``start`` to ``goal``; None when the goal is unreachable
    (impassable goal cell, or walled off)."""
    r0, c0 = check_cell(cost.shape, start, "start")
    r1, c1 = check_cell(cost.shape, goal, "goal")
    if cost[r1, c1] == 0 and (r1, c1) != (r0, c0):
        return None
    framed = _frame(cost, (r0, c0))
    Wp = cost.shape[1] + 2
    s, t = (r0 + 1) * Wp + c0 + 1, (r1 + 1) * Wp + c1 + 1
    g = np.empty(framed.size, dtype=np.int32)
    parent = np.empty(framed.size, dtype=np.int32)
    total = _astar(framed.reshape(-1), Wp, s, t, g, parent)
    if total == UNREACHABLE:
        return None
    cells = _unframe_path(parent, Wp, s, t)
    return Path(cells=cells, cost=int(total), length_cells=path_length(cells))


def path_length(cells: np.ndarray) -> float:
    """Geometric length (cells) of a path of 8-neighbour cells."""
    if len(cells) < 2:
        return 0.0
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    return float(np.sum(np.where(steps == 2, SQRT2, 1.0)))


def follow_path(path: np.ndarray, index: int, ground_truth: np.ndarray,
                max_cells: int = PlanningConfig.cells_per_step) -> tuple[int, bool]:
    """Advance along ``path`` from ``path[index]`` by up to ``max_cells`` cells.

    The robot stops before a cell it physically cannot enter: a wall of ``ground_truth``, or a
    diagonal move squeezing between two walls. Returns ``(new_index, blocked)``; ``blocked`` is
    True when a wall stopped the robot before the end of the path and the step budget.
    """
    if not 0 <= index < len(path):
        raise ValueError(f"path index {index} outside a path of {len(path)} cells")
    i = index
    while i < len(path) - 1 and i - index < max_cells:
        (r, c), (rr, cc) = path[i], path[i + 1]
        if max(abs(rr - r), abs(cc - c)) != 1:
            raise ValueError(f"path cells {i} and {i + 1} are not 8-neighbours: {(r, c)}, {(rr, cc)}")
        if ground_truth[rr, cc] or (rr != r and cc != c and ground_truth[r, cc]
                                    and ground_truth[rr, c]):
            return i, True
        i += 1
    return i, False


@nb.njit(cache=True)
def _reachable(cost, r0, c0, out):
    """Flood fill of passable cells 4-connected to the start (the start always included).

    With no corner cutting, a diagonal move needs both cells it cuts past passable, so the cells
    8-reachable under the motion model are exactly this 4-connected set.
    """
    H, W = cost.shape
    out[:, :] = False
    queue = np.empty(H * W, dtype=np.int64)
    out[r0, c0] = True
    queue[0] = r0 * W + c0
    head = 0
    tail = 1
    while head < tail:
        u = queue[head]
        head += 1
        r = u // W
        c = u - r * W
        for k in range(4):
            rr = r + _DR[k]
            cc = c + _DC[k]
            if rr < 0 or rr >= H or cc < 0 or cc >= W:
                continue
            if cost[rr, cc] != 0 and not out[rr, cc]:
                out[rr, cc] = True
                queue[tail] = rr * W + cc
                tail += 1
    return tail


def reachable_mask(cost: np.ndarray, start) -> np.ndarray:
    """bool [H, W]: cells the robot can reach from ``start`` on the cost map (one flood fill,
    the same set as the finite cells of :func:`distance_field`)."""
    r, c = check_cell(cost.shape, start, "start")
    out = np.empty(cost.shape, dtype=np.bool_)
    _reachable(np.ascontiguousarray(cost, dtype=np.int32), r, c, out)
    return out


@nb.njit(cache=True)
def _approach_cells(reach, centres, radius, out):
    H, W = reach.shape
    r2max = radius * radius
    for f in range(centres.shape[0]):
        r0 = centres[f, 0]
        c0 = centres[f, 1]
        out[f, 0] = -1
        out[f, 1] = -1
        if reach[r0, c0]:
            out[f, 0] = r0
            out[f, 1] = c0
            continue
        best = r2max + 1
        for r in range(max(r0 - radius, 0), min(r0 + radius, H - 1) + 1):
            for c in range(max(c0 - radius, 0), min(c0 + radius, W - 1) + 1):
                d2 = (r - r0) ** 2 + (c - c0) ** 2
                if d2 < best and reach[r, c]:
                    best = d2
                    out[f, 0] = r
                    out[f, 1] = c


def approach_cells(reach: np.ndarray, centres: np.ndarray, radius_cells: int) -> np.ndarray:
    """Per goal cell the cell the robot drives to: the goal itself when reachable, else the
    reachable cell nearest to it (Euclidean, first in raster order) within ``radius_cells``;
    ``[-1, -1]`` when there is none. int64 [K, 2]."""
    centres = np.ascontiguousarray(np.asarray(centres, dtype=np.int64).reshape(-1, 2))
    out = np.empty_like(centres)
    if len(centres):
        _approach_cells(reach, centres, int(radius_cells), out)
    return out


def path_blocked(path: np.ndarray, observed: np.ndarray, inflation_cells: int = 1) -> bool:
    """True when an observed wall now lies within the inflation of any cell of ``path``."""
    if len(path) == 0:
        return False
    H, W = observed.shape
    k = inflation_cells
    for dr in range(-k, k + 1):
        rr = np.clip(path[:, 0] + dr, 0, H - 1)
        for dc in range(-k, k + 1):
            cc = np.clip(path[:, 1] + dc, 0, W - 1)
            if (observed[rr, cc] == OCCUPIED).any():
                return True
    return False
