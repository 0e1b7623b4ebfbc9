"""2D LiDAR (SPEC section 2): 360 degrees, ``n_beams`` beams of ``range_m``, noise-free.

Beam geometry (shared by every ray-casting kernel of the library): beam k leaves the centre of
the robot cell at angle 2 pi k / n_beams with direction (sin, cos) in (row, col). It is walked
along its major axis: at step i = 0, 1, ..., floor(R * m) (R = range in cells,
m = max(|sin|, |cos|)) it visits the cell

    (r0 + floor(i * sin / m + 0.5), c0 + floor(i * cos / m + 0.5)),

so consecutive cells are 8-neighbours and the visited cells lie within R of the robot.
A beam stops

* at the first wall cell, which is seen occupied;
* at a diagonal step squeezing between two wall cells (the two orthogonal neighbours of the
  step are both walls): both are seen occupied, so a diagonal wall is not see-through;
* at the image border, which is opaque but not a wall (see :mod:`mapexrl.maps`).

Every cell visited before the stop (the robot cell included) is seen free. Occupied cells
never revert to free; nothing reverts to unknown.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .config import GridConfig, LidarConfig
from .grid import FREE, OCCUPIED, UNKNOWN, check_cell


def beam_directions(n_beams: int) -> tuple[np.ndarray, np.ndarray]:
    """Per beam the (row, col) increment per major-axis step, float64 [n_beams] each.

    Computed once in NumPy so that every kernel and every reference uses the same numbers.
    """
    theta = 2.0 * np.pi * np.arange(n_beams) / n_beams
    s, c = np.sin(theta), np.cos(theta)
    m = np.maximum(np.abs(s), np.abs(c))
    return s / m, c / m


def beam_steps(n_beams: int, range_cells: float) -> np.ndarray:
    """Number of steps after the origin per beam, int64 [n_beams] (floor(R * m))."""
    theta = 2.0 * np.pi * np.arange(n_beams) / n_beams
    m = np.maximum(np.abs(np.sin(theta)), np.abs(np.cos(theta)))
    return np.floor(range_cells * m + 1e-9).astype(np.int64)


@nb.njit(cache=True, inline="always")
def beam_offset(i, d):
    """Offset (cells) of the ``i``-th cell along a beam of per-cell step ``d`` (rounded)."""
    return int(math.floor(i * d + 0.5))


@nb.njit(cache=True)
def _scan(walls, observed, stamp, stamp_id, r0, c0, dr, dc, steps, free_out, hit_out):
    """Cast all beams, update ``observed`` in place.

    Returns (n_free, n_hit, n_new): the unique cells seen free / occupied in this scan are
    ``free_out[:n_free]`` / ``hit_out[:n_hit]`` (flat indices, in beam order), and ``n_new`` is
    the number of cells that were unknown before the scan.
    """
    H, W = walls.shape
    n_free = 0
    n_hit = 0
    n_new = 0
    base = r0 * W + c0
    if stamp[r0, c0] != stamp_id:
        stamp[r0, c0] = stamp_id
        free_out[n_free] = base
        n_free += 1
        if observed[r0, c0] == UNKNOWN:
            n_new += 1
            observed[r0, c0] = FREE
    for k in range(dr.shape[0]):
        sr = dr[k]
        sc = dc[k]
        pr = r0
        pc = c0
        for i in range(1, steps[k] + 1):
            r = r0 + beam_offset(i, sr)
            c = c0 + beam_offset(i, sc)
            if r < 0 or r >= H or c < 0 or c >= W:
                break
            if r != pr and c != pc and walls[pr, c] and walls[r, pc]:
                # diagonal squeeze between two wall cells: both are hit
                for (hr, hc) in ((pr, c), (r, pc)):
                    if stamp[hr, hc] != stamp_id:
                        stamp[hr, hc] = stamp_id
                        hit_out[n_hit] = hr * W + hc
                        n_hit += 1
                    if observed[hr, hc] != OCCUPIED:
                        if observed[hr, hc] == UNKNOWN:
                            n_new += 1
                        observed[hr, hc] = OCCUPIED
                break
            if walls[r, c]:
                if stamp[r, c] != stamp_id:
                    stamp[r, c] = stamp_id
                    hit_out[n_hit] = r * W + c
                    n_hit += 1
                if observed[r, c] != OCCUPIED:
                    if observed[r, c] == UNKNOWN:
                        n_new += 1
                    observed[r, c] = OCCUPIED
                break
            if stamp[r, c] != stamp_id:
                stamp[r, c] = stamp_id
                free_out[n_free] = r * W + c
                n_free += 1
            if observed[r, c] == UNKNOWN:
                observed[r, c] = FREE
                n_new += 1
            pr = r
            pc = c
    return n_free, n_hit, n_new


class ScanResult:
    """Cells seen by one scan: flat indices into the map, unique, plus how many were new."""

    __slots__ = ("free", "hit", "n_new", "shape")

    def __init__(self, free: np.ndarray, hit: np.ndarray, n_new: int, shape: tuple[int, int]):
        self.free = free
        self.hit = hit
        self.n_new = n_new
        self.shape = shape

    def free_cells(self) -> np.ndarray:
        """int64 [n, 2] ``[row, col]`` of the cells seen free."""
        return np.stack(np.unravel_index(self.free, self.shape), axis=1)

    def hit_cells(self) -> np.ndarray:
        """int64 [n, 2] ``[row, col]`` of the cells seen occupied."""
        return np.stack(np.unravel_index(self.hit, self.shape), axis=1)


class Lidar:
    """A LiDAR bound to one map size; keeps its work buffers between scans.

    Args:
        shape: (H, W) of the map in cells.
        cfg: beams and range.
        grid: resolution, to turn the range into cells.
    """

    def __init__(self, shape: tuple[int, int], cfg: LidarConfig = LidarConfig(),
                 grid: GridConfig = GridConfig()):
        self.shape = (int(shape[0]), int(shape[1]))
        self.cfg = cfg
        self.range_cells = cfg.range_m / grid.resolution_m
        self.dr, self.dc = beam_directions(cfg.n_beams)
        self.steps = beam_steps(cfg.n_beams, self.range_cells)
        self._stamp = np.zeros(self.shape, dtype=np.int32)
        self._stamp_id = 0
        cap = int(np.pi * (self.range_cells + 2) ** 2) + 8
        cap = min(cap, self.shape[0] * self.shape[1])
        self._free = np.empty(cap, dtype=np.int64)
        self._hit = np.empty(min(2 * cfg.n_beams + 8, self.shape[0] * self.shape[1]), np.int64)

    def scan(self, ground_truth: np.ndarray, observed: np.ndarray, pose) -> ScanResult:
        """Scan from ``pose`` = (row, col) on ``ground_truth`` (bool walls) and update
        ``observed`` (float32, modified in place)."""
        if ground_truth.shape != self.shape or observed.shape != self.shape:
            raise ValueError(f"map shapes {ground_truth.shape} / {observed.shape} do not match "
                             f"the LiDAR's {self.shape}")
        if observed.dtype != np.float32:
            raise ValueError(f"observed map must be float32, got {observed.dtype}")
        r, c = check_cell(self.shape, pose, "pose")
        if ground_truth[r, c]:
            raise ValueError(f"pose {(r, c)} is inside a wall")
        self._stamp_id += 1
        if self._stamp_id == np.iinfo(np.int32).max:
            self._stamp[:] = 0
            self._stamp_id = 1
        nf, nh, nn = _scan(ground_truth, observed, self._stamp, self._stamp_id, r, c,
                           self.dr, self.dc, self.steps, self._free, self._hit)
        return ScanResult(self._free[:nf].copy(), self._hit[:nh].copy(), int(nn), self.shape)
