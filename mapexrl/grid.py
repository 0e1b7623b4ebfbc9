"""Cell codes of the observed map and small helpers shared by the kernels.

The observed map O_t is float32 [H, W] with the paper's semantics: free = 0, unknown = 0.5,
occupied = 1. It can be fed to a predictor as it is.
"""
from __future__ import annotations

import numpy as np

FREE = np.float32(0.0)
UNKNOWN = np.float32(0.5)
OCCUPIED = np.float32(1.0)


def new_observed_map(shape: tuple[int, int]) -> np.ndarray:
    """An all-unknown observed map."""
    return np.full(shape, UNKNOWN, dtype=np.float32)


def check_cell(shape: tuple[int, int], cell, what: str = "cell") -> tuple[int, int]:
    """``cell`` as an int ``(row, col)`` inside ``shape``, or a ValueError that says why not."""
    try:
        r, c = (int(v) for v in np.asarray(cell).reshape(-1)[:2])
        if np.asarray(cell).size != 2:
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a (row, col) pair, got {cell!r}") from None
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise ValueError(f"{what} {(r, c)} lies outside the map of shape {shape}")
    return r, c


def check_mask(mask, shape: tuple[int, int], what: str = "mask") -> np.ndarray:
    """``mask`` as a bool array of ``shape``, or a ValueError that says what it is instead."""
    mask = np.asarray(mask)
    if mask.shape != tuple(shape) or mask.dtype != np.bool_:
        raise ValueError(f"{what} must be a bool array of the map's shape {tuple(shape)}, got "
                         f"{mask.dtype} {mask.shape}")
    return mask
