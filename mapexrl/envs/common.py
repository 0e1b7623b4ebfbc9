"""What both environments share: the map pool, predictor construction, start draws, render."""
from __future__ import annotations

from typing import Callable, Sequence, Union

import numpy as np

from ..config import Config
from ..maps import Map, load_map, start_candidates
from ..predictors import ObservedOnlyPredictor, Predictor
from ..registry import make_predictor
from ..sources import maps_for

#: a predictor, a factory building one for a map (e.g. a test double from its ground truth), or
#: a predictor name of :mod:`mapexrl.registry` (``"ensemble"``, ``"observed"``, ...)
PredictorSpec = Union[Predictor, Callable[[Map], Predictor], str, None]


def resolve_maps(maps: Union[str, Sequence[Union[str, Map]]], data_dir=None) -> list[Map]:
    """A split name (KTH, or generated stand-ins when KTH is absent), or a list of ids / Maps."""
    if isinstance(maps, str):
        return maps_for(maps, data_dir).maps
    return [m if isinstance(m, Map) else load_map(m, data_dir) for m in maps]


def build_predictor(spec: PredictorSpec, m: Map) -> Predictor:
    """The predictor of a spec for map ``m``."""
    if spec is None:
        return ObservedOnlyPredictor()
    if isinstance(spec, Predictor):
        return spec
    if isinstance(spec, str):
        return make_predictor(spec, m)
    return spec(m)


class StartSampler:
    """Draws starts uniformly from each map's start candidates (cached per map)."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self._cells: dict[str, np.ndarray] = {}

    def draw(self, m: Map, rng: np.random.Generator) -> tuple[int, int]:
        cells = self._cells.get(m.map_id)
        if cells is None:
            cells = np.argwhere(start_candidates(m, self.cfg.starts))
            self._cells[m.map_id] = cells
        r, c = cells[rng.integers(len(cells))]
        return int(r), int(c)


def render_panels(observed: np.ndarray, mean: np.ndarray | None, trajectory, frontiers,
                  resolution_m: float, title: str = "") -> np.ndarray:
    """RGB uint8 image: observed map (left) and predicted mean (right, when given), with the
    path (blue), the robot (red) and the frontier centres (orange dots)."""
    import matplotlib.pyplot as plt  # matplotlib only when rendering (mapexrl.viz picks Agg)

    from ..viz import draw_episode

    n = 2 if mean is not None else 1
    h, w = observed.shape
    fig, axes = plt.subplots(1, n, figsize=(min(6 * n, 12), max(2.5, 6 * n * h / w / n) + 0.5),
                             squeeze=False)
    draw_episode(axes[0, 0], observed, trajectory, frontiers, title="observed " + title,
                 resolution_m=resolution_m)
    if mean is not None:
        ax = axes[0, 1]
        ax.imshow(1.0 - mean, cmap="gray", vmin=0, vmax=1,
                  extent=(0, w * resolution_m, h * resolution_m, 0), interpolation="nearest")
        t = (np.asarray(trajectory, float) + 0.5) * resolution_m
        ax.plot(t[:, 1], t[:, 0], color="tab:blue", lw=1.0)
        if len(frontiers):
            f = (np.asarray(frontiers, float) + 0.5) * resolution_m
            ax.plot(f[:, 1], f[:, 0], "o", color="orange", ms=4, mec="k", mew=0.4)
        ax.set_title("predicted mean", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img


def choose_map(env, options: dict) -> Map:
    """The episode's map: ``options["map"]`` (an id or a Map) or a seeded draw from the pool."""
    m = options.get("map")
    if m is None:
        return env.maps[env.np_random.integers(len(env.maps))]
    if isinstance(m, Map):
        return m
    return env.maps_by_id.get(m) or resolve_maps([m])[0]
