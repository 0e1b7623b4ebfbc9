"""The MapExRL observation (SPEC section 6, paper section IV-B).

* **Map image**: a map (the predicted mean, or the observed map for No-Pred), robot-centred,
  padded/cropped to 1600 x 1600 cells (pad value 0.5), resized to 256 x 256, then 2 x 2
  max-pooled to 128 x 128 and stored as uint8 0..255 (channel-first, one channel). The resize
  takes the *maximum* over the cells whose centres fall in each output pixel's 6.25 x 6.25
  footprint: bilinear sampling would skip most one-cell walls and area averaging would render a
  thin wall darker than unknown space; with the maximum, walls (1) > unknown (0.5) > free (0)
  survive at any zoom. (Resize-by-max followed by the 2 x 2 max-pool is one max over a
  12.5 x 12.5-cell footprint.)
* **Frontier vector** (5 N + 1 floats): per slot i = 0..N-1 the centre relative to the robot
  (row, col) / 800 cells, the utility score, the prediction score, the path length / the budget
  in metres (B x 0.6 m, clipped to 1); then the remaining budget B_r / B. Padded slots are zeros.

:func:`policy_observation` (frontier policies) and :func:`motion_observation` (the motion
primitive) are the one place each observation is assembled: the Gymnasium environments of
:mod:`mapexrl.envs` and the trained agents of :mod:`mapexrl.rl.agents` both call them.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .config import Config
from .scoring import TopN, select_top_n

IMAGE_SIZE = 128
RESIZE = 256
PAD_VALUE = 0.5


@nb.njit(cache=True)
def _robot_image(grid, r0, c0, crop, resize, pad, out):
    H, W = grid.shape
    scale = crop / resize
    top = r0 - crop // 2
    left = c0 - crop // 2
    half = resize // 2
    for i in range(half):
        for j in range(half):
            best = 0.0
            for di in range(2):
                ii = 2 * i + di
                ra = top + int(np.ceil(ii * scale - 0.5))
                rb = top + int(np.ceil((ii + 1) * scale - 0.5))
                for dj in range(2):
                    jj = 2 * j + dj
                    ca = left + int(np.ceil(jj * scale - 0.5))
                    cb = left + int(np.ceil((jj + 1) * scale - 0.5))
                    for r in range(ra, rb):
                        inside_r = 0 <= r < H
                        for c in range(ca, cb):
                            v = grid[r, c] if inside_r and 0 <= c < W else pad
                            if v > best:
                                best = v
            out[i, j] = np.uint8(min(max(best, 0.0), 1.0) * 255.0 + 0.5)


def robot_image(grid: np.ndarray, pose, cfg: Config = Config()) -> np.ndarray:
    """uint8 [1, 128, 128] robot-centred image of ``grid`` (values in [0, 1]); the crop is
    ``2 x cfg.scoring.crop_half_cells`` cells wide (1600)."""
    out = np.empty((IMAGE_SIZE, IMAGE_SIZE), dtype=np.uint8)
    _robot_image(np.ascontiguousarray(grid, dtype=np.float32), int(pose[0]), int(pose[1]),
                 2 * cfg.scoring.crop_half_cells, RESIZE, PAD_VALUE, out)
    return out[None]


def frontier_vector(decision, cfg: Config | None = None, use_prediction: bool = True,
                    slots: TopN | None = None) -> np.ndarray:
    """float32 [5 N + 1] frontier features of a decision's top-N slots (module docstring);
    ``slots``: the decision's :func:`decision_slots`, when already known. ``cfg`` (here and
    below): None = the configuration of the decision's simulator."""
    cfg = cfg or decision.sim.cfg
    n = cfg.scoring.top_n
    if slots is None:
        slots = decision_slots(decision, cfg, use_prediction)
    feats = np.zeros((n, 5), dtype=np.float32)
    budget_m = cfg.episode.budget_steps * cfg.planning.cells_per_step * decision.resolution_m
    half = cfg.scoring.crop_half_cells
    for i, k in enumerate(slots.index):
        if k < 0:
            continue
        rel = (decision.centres[k] - np.asarray(decision.pose)) / half
        feats[i] = (rel[0], rel[1], decision.utility[k],
                    decision.prediction[k] if use_prediction else 0.0,
                    min(decision.path_m[k] / budget_m, 1.0))
    budget = decision.remaining_budget / cfg.episode.budget_steps
    return np.concatenate([feats.reshape(-1), np.float32([budget])]).astype(np.float32)


def decision_slots(decision, cfg: Config | None = None, use_prediction: bool = True) -> TopN:
    """The N slots: by prediction score, or (No-Pred) by utility score."""
    cfg = cfg or decision.sim.cfg
    if use_prediction:
        return decision.top_n
    return select_top_n(decision.utility, decision.utility, decision.centres,
                        decision.euclidean_m, decision.candidate & decision.in_crop,
                        decision.resolution_m, cfg.scoring)


def policy_observation(decision, cfg: Config | None = None, use_prediction: bool = True
                       ) -> tuple[dict, TopN]:
    """The frontier policy's observation of a decision, ``{"map": uint8 [1, 128, 128],
    "frontiers": float32 [5 N + 1]}``, and the N slots an action indexes (:func:`slot_frontier`).
    ``use_prediction=False`` is No-Pred's: the observed map, slots by utility score, prediction
    scores zeroed."""
    cfg = cfg or decision.sim.cfg
    slots = decision_slots(decision, cfg, use_prediction)
    grid = decision.mean if use_prediction else decision.observed
    return ({"map": robot_image(grid, decision.pose, cfg),
             "frontiers": frontier_vector(decision, cfg, use_prediction, slots)}, slots)


def terminal_observation(grid: np.ndarray, pose, remaining_budget: int, cfg: Config = Config()) -> dict:
    """The frontier observation once the episode has ended: the map image, no slot, B_r / B."""
    vec = np.zeros(5 * cfg.scoring.top_n + 1, np.float32)
    vec[-1] = remaining_budget / cfg.episode.budget_steps
    return {"map": robot_image(grid, pose, cfg), "frontiers": vec}


def slot_frontier(action, slots: TopN) -> int:
    """The frontier (index into the decision's frontiers) an action picks: the argmax of the
    action over the valid slots."""
    action = np.asarray(action, dtype=np.float64).reshape(-1)
    return int(slots.index[int(np.argmax(np.where(slots.valid, action, -np.inf)))])


def motion_observation(observed: np.ndarray, pose, remaining_budget: int, cfg: Config = Config()) -> dict:
    """The motion-primitive policy's observation: ``{"map": the robot-centred observed map,
    "budget": float32 [B_r / B]}``."""
    return {"map": robot_image(observed, pose, cfg),
            "budget": np.float32([remaining_budget / cfg.episode.budget_steps])}
