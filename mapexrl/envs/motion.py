"""The motion-primitive environment of the RL Motion Primitive baseline (Zwecher et al. 2022 style)."""
from __future__ import annotations

from typing import Any, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..config import Config
from ..maps import Map
from ..motion import CHECK_EVERY, MOVES, apply_move
from ..observation import IMAGE_SIZE, motion_observation
from ..simulator import Simulator
from .common import (PredictorSpec, StartSampler, build_predictor, choose_map, render_panels,
                     resolve_maps)

#: reward per newly observed cell (a cell is 0.01 m^2: 1 per 10 m^2 seen)
NEW_CELL_REWARD = 0.01 / 10
#: penalty when a move runs into a wall (the robot stops before it)
COLLISION_PENALTY = 2.0


class MotionPrimitiveEnv(gym.Env):
    """Exploration by compass moves, the action space of most RL exploration work.

    | | |
    |---|---|
    | observation | ``Dict(map=Box(0, 255, (1, 128, 128), uint8), budget=Box(0, 1, (1,)))``: the robot-centred observed map (same image as MapExRL's No-Pred) and B_r / B |
    | action | ``Discrete(8)``: N, NE, E, SE, S, SW, W, NW (:data:`MOVES`) |
    | reward | ``NEW_CELL_REWARD`` x newly observed cells - ``COLLISION_PENALTY`` on a move into a wall |
    | termination | budget spent (one move = one unit), predicted IoU >= 0.95 or no reachable frontier (checked every ``CHECK_EVERY`` steps) |
    | truncation | never |
    | ids | ``mapexrl/MotionPrimitive-v0`` |

    Table II scores this method like every other: the paper's reward from the final IoU and B_r
    (``info["episode_summary"]``), not the shaping reward above. Arguments as
    :class:`~mapexrl.envs.frontier.FrontierExplorationEnv`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(self, maps: Union[str, Sequence[Union[str, Map]]] = "train",
                 predictor: PredictorSpec = None, cfg: Config = Config(), data_dir=None,
                 render_mode: str | None = None):
        self.cfg = cfg
        self.maps = resolve_maps(maps, data_dir)
        self.maps_by_id = {m.map_id: m for m in self.maps}
        self.predictor_spec = predictor
        self.render_mode = render_mode
        self.observation_space = spaces.Dict({
            "map": spaces.Box(0, 255, (1, IMAGE_SIZE, IMAGE_SIZE), dtype=np.uint8),
            "budget": spaces.Box(0.0, 1.0, (1,), dtype=np.float32),
        })
        self.action_space = spaces.Discrete(len(MOVES))
        self._starts = StartSampler(cfg)
        self._sims: dict[str, Simulator] = {}
        self.sim: Simulator | None = None

    def _observe(self) -> dict:
        sim = self.sim
        return motion_observation(sim.observed, sim.pose, sim.remaining_budget, self.cfg)

    def _info(self, collided: bool = False) -> dict:
        sim = self.sim
        info = {"map": sim.map.map_id, "pose": sim.pose, "remaining_budget": sim.remaining_budget,
                "steps": sim.steps, "collided": collided}
        if sim.done:
            info["episode_summary"] = sim.summary()
        return info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        m = choose_map(self, options)
        start = options.get("start") or self._starts.draw(m, self.np_random)
        sim = self._sims.get(m.map_id)
        if sim is None:
            sim = self._sims[m.map_id] = Simulator(m, build_predictor(self.predictor_spec, m),
                                                   self.cfg)
        self.sim = sim
        sim.reset(start)
        return self._observe(), self._info()

    def step(self, action):
        if self.sim is None or self.sim.done:
            raise RuntimeError("call reset() before step(), and again after the episode ends")
        collided, new = apply_move(self.sim, action)
        reward = NEW_CELL_REWARD * new - (COLLISION_PENALTY if collided else 0.0)
        return self._observe(), float(reward), self.sim.done, False, self._info(collided)

    def render(self):
        if self.render_mode != "rgb_array" or self.sim is None:
            return None
        return render_panels(self.sim.observed, None, self.sim.log.trajectory, np.zeros((0, 2)),
                             self.sim.map.resolution_m, self.sim.map.map_id)
