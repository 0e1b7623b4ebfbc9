"""Motion primitives: the 8 compass moves of the RL Motion Primitive baseline and one step of
them in the simulator, shared by :class:`mapexrl.envs.MotionPrimitiveEnv` and
:class:`mapexrl.rl.agents.MotionPrimitivePolicy`."""
from __future__ import annotations

import numpy as np

from .simulator import Simulator

#: 8 compass moves (drow, dcol) in cells: N, NE, E, SE, S, SW, W, NW. Straight moves are 6 cells
#: (0.6 m); diagonal ones 4 + 4 cells (0.57 m), the grid move closest to 0.6 m.
MOVES = np.array([(-6, 0), (-4, 4), (0, 6), (4, 4), (6, 0), (4, -4), (0, -6), (-4, -4)])
#: the IoU and "no reachable frontier" are checked every this many steps, and at the end
CHECK_EVERY = 10


def apply_move(sim: Simulator, action: int) -> tuple[bool, int]:
    """One motion-primitive step in ``sim``: the move of ``action``, then the termination check
    every ``CHECK_EVERY`` steps and when the budget is spent. Returns (collided, newly observed
    cells). The environment and :class:`mapexrl.rl.agents.MotionPrimitivePolicy` both step
    through it."""
    dr, dc = MOVES[int(action)]
    collided, new = sim.move(int(dr), int(dc))
    if sim.remaining_budget <= 0 or sim.steps % CHECK_EVERY == 0:
        sim.check_termination()
    return collided, new
