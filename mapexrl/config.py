"""Typed configuration shared by the library, the CLI and the notebooks.

Every constant of the simulator lives here once; modules take a config object (or the
field they need) instead of repeating numbers. Units are stated per field: cells are
grid cells of the simulator map (0.1 m), metres are metres.

The run options a user sets (:data:`OPTIONS`: ``budget``, ``top_n``, ``starts``, ``seed``,
``data``) have one name everywhere: the CLI flag (``--budget``, ``--top-n``, ...), the papermill
parameter of the notebooks, and the keyword of :func:`configure`, which turns them into a
:class:`Config`.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

#: Root of the repository (the folder holding ``pyproject.toml``).
REPO_ROOT = Path(__file__).resolve().parents[1]

#: File name of a trained policy (an SB3 policy without optimizer state: what evaluation loads).
POLICY_FILE = "policy.pt"

#: Environment variable naming the folder of maps in MapEx format.
DATA_ENV_VAR = "MAPEXRL_DATA"

#: Where the KTH maps are looked for when neither an argument nor the variable names a folder.
DEFAULT_DATA_DIR = REPO_ROOT.parent / "shared" / "data" / "kth_test_maps"


@dataclass(frozen=True)
class GridConfig:
    """Resolutions of the source files and of the simulator grid."""

    raw_resolution_m: float = 0.05
    """Resolution of ``occ_map.npy`` / ``valid_space.npy`` as MapEx ships them (m/px)."""
    resolution_m: float = 0.1
    """Resolution of the simulator grid after the 2x2 reduction (m/cell)."""

    @property
    def reduction(self) -> int:
        return int(round(self.resolution_m / self.raw_resolution_m))


@dataclass(frozen=True)
class LidarConfig:
    """2D LiDAR of SPEC section 2: 360 degrees, noise-free, known pose."""

    n_beams: int = 2500
    """Beams per scan, evenly spaced over 360 degrees."""
    range_m: float = 20.0
    """Maximum range (m); 200 cells at 0.1 m."""


@dataclass(frozen=True)
class PlanningConfig:
    """Cost map and motion of SPEC section 2."""

    inflation_cells: int = 1
    """Observed walls are dilated by a (2k+1)x(2k+1) square; k = 1 gives the 3x3 kernel."""
    max_cell_cost: int = 10
    """Free-cell cost is clip(max_cell_cost - d, 1, max_cell_cost), d = chessboard distance
    (cells) to the nearest non-free cell (MapEx)."""
    unknown_cost: int = 10
    """Cost of entering an unknown cell: traversable, at the highest free-cell cost."""
    cells_per_step: int = 6
    """One simulator step advances up to this many path cells (0.6 m)."""
    goal_tolerance_m: float = 1.0
    """A goal counts as reached within this Euclidean distance (m)."""
    detour_factor: float = 2.0
    detour_slack_cells: float = 50.0
    """A drive is abandoned (goal unreachable) when replanning around newly seen walls would
    make it longer than detour_factor x its first path + detour_slack_cells (cells)."""
    exterior_drivable: bool = False
    """True: the free space outside the building (``Map.exterior``) is drivable and holds
    frontiers, as before issue 14; False: the robot stays in the building."""


@dataclass(frozen=True)
class FrontierConfig:
    """Frontier extraction of SPEC section 3."""

    min_cells: int = 10
    """Groups of *more* than this many 8-connected frontier cells are kept."""


@dataclass(frozen=True)
class MetricConfig:
    """Predicted-map IoU of SPEC section 5."""

    dilation_cells: int = 5
    """Square dilation kernel (cells) applied to the prediction and the ground truth: 50 cm."""
    occupied_threshold: float | None = None
    """Predicted mean >= this counts as occupied; None (the default): the predictor's own
    threshold (``Predictor.wall_threshold``: 0.5, or the calibrated one a predictor's manifest
    records, :mod:`mapexrl.prediction.calibrate`)."""


#: Values of ``ScoringConfig.prediction_stop_rule``.
PREDICTION_STOP_RULES = ("per_cell", "accumulate")
#: Values of ``ScoringConfig.prediction_uncertainty``.
PREDICTION_UNCERTAINTIES = ("total", "variance")


@dataclass(frozen=True)
class ScoringConfig:
    """Frontier scoring and the top-N slots (SPEC section 6)."""

    n_beams: int = 250
    """Beams per frontier raycast (MapEx)."""
    range_m: float = 20.0
    """Raycast range (m)."""
    stop_probability: float = 0.8
    """Stop threshold of the probabilistic raycast (see ``prediction_stop_rule``)."""
    prediction_stop_rule: str = "per_cell"
    """Where a beam of the prediction score stops: ``"per_cell"`` at the first cell whose
    predicted mean is >= stop_probability (MapEx); ``"accumulate"`` once the summed mean of the
    visited cells reaches it (SPEC's form, the default before issue 14)."""
    prediction_uncertainty: str = "total"
    """What the prediction score sums over the cells its beams visit: ``"total"`` the ensemble's
    total predictive variance p(1 - p) of the ensemble mean p on cells unknown now (issue 14);
    ``"variance"`` the variance across the members (SPEC, the paper; the default before). The
    MapEx baseline's score always sums the variance across the members, as MapEx does."""
    top_n: int = 10
    """Frontier slots of the policy (N)."""
    dedup_radius_m: float = 5.0
    dedup_score_tol: float = 0.01
    crop_half_cells: int = 800
    """Half width (cells) of the robot-centred map; frontiers beyond it are not candidates."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Budget, termination and reward (SPEC sections 2 and 7)."""

    budget_steps: int = 500
    """B: steps per episode (one step = up to 6 path cells, about 0.6 m; 500 steps ~ 300 m)."""
    iou_stop: float = 0.95
    """The episode ends once the predicted-map IoU reaches this (:data:`NEVER` = never)."""
    iou_every_k_steps: int = 0
    """Besides every decision and the end, evaluate the IoU every k steps (0 = never): denser
    IoU-versus-distance curves at the cost of one prediction per evaluation."""
    reward_iou_offset: float = 0.4
    """delta_IoU of the paper's reward max(0, IoU - delta) * reward_iou_scale + B_r."""
    reward_iou_scale: float = 1000.0
    """The IoU's weight in the paper's reward (and in the user study's IoU x 1000 + B_r)."""


@dataclass(frozen=True)
class StartConfig:
    """Start-position sampler."""

    min_wall_distance_m: float = 0.3
    """Starts are at least this far (Euclidean, cell centre to wall cell centre) from any wall."""


@dataclass(frozen=True)
class EvaluationConfig:
    """The evaluation protocol (SPEC section 9)."""

    starts: int = 15
    """Starts per map: the first ``starts`` of the fixed file where it lists the map, else drawn."""
    seed: int = 20250301
    """Seed of drawn starts and of the episodes (an episode's seed: this, its map id and its
    start index; :func:`mapexrl.evaluation.episode_seed`)."""


@dataclass(frozen=True)
class Config:
    """Everything a run needs; written next to its results."""

    grid: GridConfig = field(default_factory=GridConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    frontiers: FrontierConfig = field(default_factory=FrontierConfig)
    metric: MetricConfig = field(default_factory=MetricConfig)
    starts: StartConfig = field(default_factory=StartConfig)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    data_dir: str | None = None
    """Folder of maps in MapEx format; None = $MAPEXRL_DATA, else the shared KTH folder."""

    def to_dict(self) -> dict:
        return asdict(self)


#: an ``iou_stop`` no IoU reaches: episodes that run until the budget or the frontiers end
NEVER = float("inf")

#: the run options, one name for the CLI flag (``--top-n``), the notebook parameter and
#: :func:`configure`: option -> (section of :class:`Config`, field, help)
OPTIONS: dict[str, tuple[str, str, str]] = {
    "budget": ("episode", "budget_steps", "B: steps per episode (one step <= 0.6 m)"),
    "top_n": ("scoring", "top_n", "N: frontier slots of the policy (a trained policy fixes it)"),
    "starts": ("evaluation", "starts", "starts per map (the fixed file where it lists the map, else drawn)"),
    "seed": ("evaluation", "seed", "seed of drawn starts and of the episodes"),
}


def configure(cfg: Config | None = None, data=None, **options) -> Config:
    """``cfg`` (default: the paper's) with the :data:`OPTIONS` that are not None set, and the
    data folder ``data`` (None: keep ``cfg.data_dir``)::

        configure(budget=300, top_n=5, data="my_maps")
    """
    cfg = cfg or Config()
    unknown = set(options) - set(OPTIONS)
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(sorted(unknown))}; known: "
                         f"{', '.join(OPTIONS)}, data")
    for name, value in options.items():
        if value is None:
            continue
        section, key, _ = OPTIONS[name]
        if not isinstance(value, int) or value <= 0:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
        cfg = replace(cfg, **{section: replace(getattr(cfg, section), **{key: value})})
    if data is not None:
        cfg = replace(cfg, data_dir=str(data))
    return cfg


def option_default(name: str, cfg: Config | None = None):
    """The value of option ``name`` in ``cfg`` (default: the paper's config)."""
    section, key, _ = OPTIONS[name]
    return getattr(getattr(cfg or Config(), section), key)


def resolve_data_dir(data_dir: str | os.PathLike | None = None) -> Path:
    """Folder holding one sub-folder per map (MapEx format).

    Order: the argument, then ``$MAPEXRL_DATA``, then ``../shared/data/kth_test_maps`` beside
    the repository. A folder that holds ``kth_test_maps/`` (a MapEx clone) is accepted too.
    The folder is returned even if it does not exist; :func:`mapexrl.maps.available_maps`
    tells whether maps are there.
    """
    if data_dir is None:
        data_dir = os.environ.get(DATA_ENV_VAR) or DEFAULT_DATA_DIR
    path = Path(data_dir).expanduser()
    if (path / "kth_test_maps").is_dir():
        path = path / "kth_test_maps"
    return path
