"""Rules that turn a predicted mean map into the binary wall map of the IoU (SPEC section 5).

* ``threshold``: a cell is a wall where the mean is at least the threshold
  (``Predictor.wall_threshold``; the rule of every predictor whose manifest names none).
* ``ridge``: the same cut, kept only on the *ridges* of the mean on the predictor's grid
  (``FACTOR`` x ``FACTOR`` blocks of map cells): a block is kept where, along the rows or along
  the columns, its mean is at least that of both neighbours and above one of them (non-maximum
  suppression across a wall, as an edge detector thins its edges; the strict half keeps a flat
  run along a wall from passing), so a blurred wall becomes a line one block thick.

Why a ridge: the metric credits a true wall cell when a predicted wall lies within its 50 cm
tolerance, but charges a false wall for *every* predicted cell farther than that from a true
wall. A blurred wall cut low comes out as a thick band whose outer cells are false walls; its
ridge covers the same true wall within the tolerance at a fraction of that cost, so a lower cut
pays. On the building-held-out validation (``python -m mapexrl.prediction.calibrate --rule
ridge``) it is worth several hundredths of IoU at low coverage; see ``docs/predictor.md``.

A predictor carries its rule as ``Predictor.wall_rule`` beside its threshold (an ensemble reads
both from its manifest, written by the calibration); the IoU metric, the quality tables, the
diagnostics and the planning-value benchmark all binarise through :func:`predicted_walls`. The
imagined building of the lookahead planner keeps the plain cut of its own threshold.

:func:`predicted_walls` is the one entry point; :func:`ridge_blocks_reference` is the slow
reference the tests hold the vectorised form to.
"""
from __future__ import annotations

import numpy as np

#: the predictor's grid: blocks of BLOCK x BLOCK map cells (0.2 m at the maps' 0.1 m;
#: ``mapexrl.prediction.data.FACTOR`` is this value)
BLOCK = 2
FACTOR = BLOCK


def block_count(mask: np.ndarray, factor: int = FACTOR) -> np.ndarray:
    """uint8 [ceil(H/f), ceil(W/f)]: True cells per f x f block (the border padded with False)."""
    h, w = mask.shape
    m = np.pad(mask, ((0, (-h) % factor), (0, (-w) % factor)))
    H, W = m.shape[0] // factor, m.shape[1] // factor
    return m.reshape(H, factor, W, factor).sum(axis=(1, 3)).astype(np.uint8)


def to_fine(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """An array on the predictor's grid (last two axes) repeated to the simulator cells of a map
    of ``shape``, the inverse of the 2 x 2 blocking (the border cropped back)."""
    return np.repeat(np.repeat(a, FACTOR, -2), FACTOR, -1)[..., :shape[0], :shape[1]]

#: the rules :func:`predicted_walls` knows
WALL_RULES = ("threshold", "ridge")


def check_rule(rule: str) -> str:
    """``rule`` if it is one of :data:`WALL_RULES`, else a ValueError naming them."""
    if rule not in WALL_RULES:
        raise ValueError(f"unknown wall rule {rule!r}; known: {', '.join(WALL_RULES)}")
    return rule


def block_mean(a: np.ndarray, factor: int = FACTOR) -> np.ndarray:
    """float32 [ceil(H / factor), ceil(W / factor)]: the mean of each block of ``a`` (a border
    block averages the cells it has; a block of equal values gives that value exactly)."""
    a = np.asarray(a, dtype=np.float64)   # exact for blocks of equal float32 values
    h, w = a.shape
    ph, pw = (-h) % factor, (-w) % factor
    s = np.pad(a, ((0, ph), (0, pw))).reshape((h + ph) // factor, factor, (w + pw) // factor, factor)
    return (s.sum(axis=(1, 3)) / block_count(np.ones(a.shape, bool), factor)).astype(np.float32)


def ridge_blocks(p: np.ndarray) -> np.ndarray:
    """bool [h, w]: cells of ``p`` that, along the rows or along the columns, are at least as
    high as both neighbours and higher than one of them (the border repeated outwards, so an
    edge cell must rise above its one inner neighbour on that axis)."""
    p = np.asarray(p, dtype=np.float32)
    if p.ndim != 2:
        raise ValueError(f"ridge of a {p.ndim}-d array: expected a 2-d map")
    q = np.pad(p, 1, mode="edge")
    c = q[1:-1, 1:-1]
    out = np.zeros(p.shape, dtype=bool)
    for a, b in ((q[:-2, 1:-1], q[2:, 1:-1]), (q[1:-1, :-2], q[1:-1, 2:])):
        out |= (c >= a) & (c >= b) & ((c > a) | (c > b))
    return out


def ridge_blocks_reference(p: np.ndarray) -> np.ndarray:
    """The slow reference of :func:`ridge_blocks` (loops over the cells)."""
    h, w = p.shape
    out = np.zeros((h, w), dtype=bool)
    for r in range(h):
        for c in range(w):
            v = p[r, c]
            up, dn = p[max(r - 1, 0), c], p[min(r + 1, h - 1), c]
            lf, rt = p[r, max(c - 1, 0)], p[r, min(c + 1, w - 1)]
            out[r, c] = any(v >= a and v >= b and (v > a or v > b)
                            for a, b in ((up, dn), (lf, rt)))
    return out


def predicted_walls(mean: np.ndarray, threshold: float, rule: str = "threshold") -> np.ndarray:
    """bool [H, W]: the predicted walls of ``mean`` (map cells) under ``rule`` at ``threshold``
    (the module docstring). For ``ridge`` the cut and the ridge are taken on the block means of
    the predictor's grid and repeated back to the map cells."""
    check_rule(rule)
    if not 0.0 < float(threshold) < 1.0:
        raise ValueError(f"wall threshold {threshold}: expected a probability in (0, 1)")
    mean = np.asarray(mean)
    if mean.ndim != 2:
        raise ValueError(f"predicted mean of shape {mean.shape}: expected a 2-d map")
    if rule == "threshold":
        return mean >= threshold
    coarse = block_mean(mean)
    return to_fine((coarse >= threshold) & ridge_blocks(coarse), mean.shape)
