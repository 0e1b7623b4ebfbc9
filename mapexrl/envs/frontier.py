"""The MapExRL frontier environment: one step = one decision (drive to a chosen frontier)."""
from __future__ import annotations

from typing import Any, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..config import Config
from ..maps import Map
from ..observation import IMAGE_SIZE, policy_observation, slot_frontier, terminal_observation
from ..simulator import Decision, Simulator
from .common import (PredictorSpec, StartSampler, build_predictor, choose_map, render_panels,
                     resolve_maps)


class FrontierExplorationEnv(gym.Env):
    """Frontier selection with predicted-map context (paper section IV).

    | | |
    |---|---|
    | observation | ``Dict(map=Box(0, 255, (1, 128, 128), uint8), frontiers=Box(-1, 1, (5N+1,)))``: the robot-centred predicted mean (observed map with ``use_prediction=False``) and the frontier vector of :mod:`mapexrl.observation` |
    | action | ``Box(-1, 1, (N,))``; the argmax over the valid slots is the frontier driven to |
    | reward | ``max(0, IoU - 0.4) * 1000 + B_r`` when the episode ends, 0 otherwise |
    | termination | budget spent, predicted IoU >= 0.95, or no reachable frontier |
    | truncation | never (the budget bounds every episode) |
    | ids | ``mapexrl/FrontierExploration-v0`` |

    Args:
        maps: a split name (``"train"`` by default; generated stand-ins without KTH data), or a
            list of map ids / :class:`Map` objects to draw episodes from.
        predictor: a :class:`~mapexrl.predictors.Predictor`, a factory ``Map -> Predictor``, a
            predictor name of :mod:`mapexrl.registry`, or None for the observed-only predictor.
        use_prediction: False gives the No-Pred variant (observed map in the image, prediction
            scores zeroed, slots ranked by utility score).
        cfg: the configuration.
        data_dir: folder of maps for ids/split names.
        render_mode: None or ``"rgb_array"``.

    ``reset(seed=..., options={"map": id or Map, "start": (row, col)})`` takes the map and start
    from ``options``; otherwise both are drawn with the environment's seeded generator.
    ``info`` carries the episode summary once the episode ends (``info["episode_summary"]``);
    ``env.slots`` are the current decision's N slots (:class:`~mapexrl.scoring.TopN`: the frontier
    each action index stands for).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, maps: Union[str, Sequence[Union[str, Map]]] = "train",
                 predictor: PredictorSpec = None, use_prediction: bool = True,
                 cfg: Config = Config(), data_dir=None, render_mode: str | None = None):
        self.cfg = cfg
        self.maps = resolve_maps(maps, data_dir)
        self.maps_by_id = {m.map_id: m for m in self.maps}
        self.predictor_spec = predictor
        self.use_prediction = use_prediction
        self.render_mode = render_mode
        n = cfg.scoring.top_n
        self.observation_space = spaces.Dict({
            "map": spaces.Box(0, 255, (1, IMAGE_SIZE, IMAGE_SIZE), dtype=np.uint8),
            "frontiers": spaces.Box(-1.0, 1.0, (5 * n + 1,), dtype=np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
        self._starts = StartSampler(cfg)
        self._sims: dict[str, Simulator] = {}
        self.sim: Simulator | None = None
        self.decision: Decision | None = None
        self.slots = None

    # ------------------------------------------------------------------------------------
    def _simulator(self, m: Map) -> Simulator:
        sim = self._sims.get(m.map_id)
        if sim is None:
            sim = Simulator(m, build_predictor(self.predictor_spec, m), self.cfg)
            self._sims[m.map_id] = sim
        return sim

    def _observe(self) -> dict:
        obs, self.slots = policy_observation(self.decision, self.cfg, self.use_prediction)
        return obs

    def _terminal_obs(self) -> dict:
        sim = self.sim
        grid = sim.predict()[0] if self.use_prediction else sim.observed
        return terminal_observation(grid, sim.pose, sim.remaining_budget, self.cfg)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        for _ in range(100):
            m = choose_map(self, options)
            start = options.get("start") or self._starts.draw(m, self.np_random)
            self.sim = self._simulator(m)
            self.sim.reset(start)
            self.decision = self.sim.decide()
            if self.decision is not None:
                return self._observe(), self._info()
            if "start" in options:
                raise ValueError(f"the episode from start {start} on {m.map_id} ends before the "
                                 f"first decision ({self.sim.end_reason})")
        raise RuntimeError("could not draw a start with a frontier to explore in 100 tries")

    def _info(self) -> dict:
        sim = self.sim
        info = {"map": sim.map.map_id, "pose": sim.pose, "remaining_budget": sim.remaining_budget,
                "steps": sim.steps}
        if self.decision is not None:
            info["action_mask"] = self.slots.valid.copy()
        if sim.done:
            info["episode_summary"] = sim.summary()
        return info

    def step(self, action):
        if self.sim is None or self.decision is None:
            raise RuntimeError("call reset() before step(), and again after the episode ends")
        self.sim.drive(self.decision, slot_frontier(action, self.slots))
        self.decision = self.sim.decide()
        if self.decision is None:
            return self._terminal_obs(), float(self.sim.reward), True, False, self._info()
        return self._observe(), 0.0, False, False, self._info()

    def render(self):
        if self.render_mode != "rgb_array" or self.sim is None:
            return None
        d = self.decision
        mean = (d.mean if d is not None else self.sim.predict()[0]) if self.use_prediction else None
        fr = d.centres[d.candidate] if d is not None else np.zeros((0, 2))
        return render_panels(self.sim.observed, mean, self.sim.log.trajectory, fr,
                             self.sim.map.resolution_m,
                             f"{self.sim.map.map_id}  B_r={self.sim.remaining_budget}")
