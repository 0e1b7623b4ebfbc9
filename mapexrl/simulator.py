"""The exploration simulator (SPEC section 2): one class, no rendering.

An episode: the robot starts with an all-unknown map and scans. At each **decision** the
simulator predicts the map, extracts frontiers and evaluates the predicted-map IoU; a planner
picks a frontier; the robot then **drives** there: each step follows up to 6 cells of the
planned path, scans, and costs one unit of the budget B (also when cut short at the goal).
The drive ends when the robot is within 1 m of the frontier centre, at the end of its path, when
the goal becomes unreachable (a newly seen wall blocks the path and no new path exists, or the
new path would make the drive longer than ``detour_factor`` x the first plan +
``detour_slack_cells``: optimistic paths through unknown space otherwise chase a goal behind
walls across the whole building), or when the episode ends. The episode ends when the budget is spent, when the
predicted IoU reaches 0.95, or when no reachable frontier remains.

The IoU is evaluated at every decision and at the end (and every ``iou_every_k_steps`` steps
when that is set); those points form the IoU-versus-distance curve. Nothing here is random: the
same map, start and decisions give the same trajectory, bit for bit.

The free space outside the building (``Map.exterior``) is not drivable and holds no frontier
(``PlanningConfig.exterior_drivable`` restores the old behaviour); the LiDAR sees it as any free
space.

Frontier candidates at a decision are the frontiers with a reachable *approach cell* (the
centre itself, or the nearest reachable cell within the goal tolerance), not already within the
goal tolerance of the robot, and not a goal that just failed without the robot moving.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from .config import Config, EpisodeConfig
from .frontiers import Frontiers, find_frontiers
from .grid import new_observed_map
from .lidar import Lidar
from .maps import Map
from .metrics import IoUMetric, coverage
from .planning import (DistanceField, approach_cells, astar, cost_map, distance_field,
                       follow_path, path_blocked, path_length, reachable_mask)
from .predictors import Predictor
from .scoring import FrontierRaycaster, min_max, select_top_n, uncertainty_fields, TopN

#: Why an episode ended.
END_BUDGET, END_IOU, END_NO_FRONTIER = "budget", "iou", "no_frontier"
#: Why a drive ended.
DRIVE_REACHED, DRIVE_UNREACHABLE, DRIVE_ENDED = "reached", "unreachable", "episode_ended"


class Decision:
    """Everything a planner may look at when it picks the next frontier.

    Scores are computed on first access, so a planner pays only for what it reads.
    Arrays indexed by frontier have length K = ``len(frontiers)``; coordinates are ``[row, col]``.
    """

    def __init__(self, sim: "Simulator", mean: np.ndarray, variance: np.ndarray, iou: float):
        self.sim = sim
        self.pose = sim.pose
        self.remaining_budget = sim.remaining_budget
        self.budget = sim.cfg.episode.budget_steps
        self.observed = sim.observed
        self.mean = mean
        self.variance = variance
        self.iou = iou
        self.resolution_m = sim.map.resolution_m
        self.frontiers: Frontiers = find_frontiers(sim.observed, sim.cfg.frontiers, sim.keep_out)
        self.cost = cost_map(sim.observed, sim.cfg.planning, sim.keep_out)
        self.reach = reachable_mask(self.cost, self.pose)
        tol_cells = sim.cfg.planning.goal_tolerance_m / self.resolution_m
        self.approach = approach_cells(self.reach, self.frontiers.centres, int(np.floor(tol_cells)))
        centres = self.frontiers.centres
        self.euclidean_m = (np.hypot(centres[:, 0] - self.pose[0], centres[:, 1] - self.pose[1])
                            * self.resolution_m)
        failed = np.array([tuple(c) in sim.failed_goals for c in centres], dtype=bool)
        self.candidate = ((self.approach[:, 0] >= 0)
                          & (self.euclidean_m > sim.cfg.planning.goal_tolerance_m) & ~failed)

    def __len__(self) -> int:
        return len(self.frontiers)

    @property
    def centres(self) -> np.ndarray:
        return self.frontiers.centres

    @functools.cached_property
    def field(self) -> DistanceField:
        """One Dijkstra pass from the robot (path lengths to every frontier)."""
        return distance_field(self.cost, self.pose)

    @functools.cached_property
    def path_m(self) -> np.ndarray:
        """float64 [K] path length (m) to each approach cell; inf for unreachable frontiers."""
        out = np.full(len(self), np.inf)
        ok = self.approach[:, 0] >= 0
        out[ok] = self.field.path_lengths(self.approach[ok]) * self.resolution_m
        return out

    @functools.cached_property
    def _visible(self) -> tuple[np.ndarray, np.ndarray]:
        fields = uncertainty_fields(self.observed, self.mean, self.variance)
        unknown, sums = self.sim.raycaster.visible(self.observed, self.mean, fields, self.centres)
        return unknown, sums

    @property
    def visible_unknown(self) -> np.ndarray:
        """int64 [K] distinct unknown cells visible from each centre (observed-map raycast)."""
        return self._visible[0]

    @property
    def visible_variance(self) -> np.ndarray:
        """float64 [K] variance across the members summed over the probabilistic raycast from
        each centre (MapEx's score)."""
        return self._visible[1][:, 0]

    @property
    def visible_total_variance(self) -> np.ndarray:
        """float64 [K] total predictive variance (:func:`~mapexrl.scoring.total_variance`)
        summed over the same raycast."""
        return self._visible[1][:, 1]

    @property
    def visible_uncertainty(self) -> np.ndarray:
        """float64 [K] what the prediction score sums: ``cfg.scoring.prediction_uncertainty``."""
        if self.sim.cfg.scoring.prediction_uncertainty == "variance":
            return self.visible_variance
        return self.visible_total_variance

    def _normalised(self, raw: np.ndarray, dist_m: np.ndarray) -> np.ndarray:
        out = np.zeros(len(self))
        c = self.candidate
        out[c] = min_max(raw[c] / np.maximum(dist_m[c], self.resolution_m))
        return out

    @functools.cached_property
    def utility(self) -> np.ndarray:
        """float64 [K] utility score (min-max over candidates; 0 for non-candidates)."""
        return self._normalised(self.visible_unknown.astype(np.float64), self.path_m)

    @functools.cached_property
    def prediction(self) -> np.ndarray:
        """float64 [K] prediction score (min-max over candidates; 0 for non-candidates)."""
        return self._normalised(self.visible_uncertainty, self.path_m)

    @functools.cached_property
    def mapex_score(self) -> np.ndarray:
        """float64 [K] MapEx's score: visible variance / Euclidean distance (-inf off candidates)."""
        out = np.full(len(self), -np.inf)
        c = self.candidate
        out[c] = self.visible_variance[c] / np.maximum(self.euclidean_m[c], self.resolution_m)
        return out

    @functools.cached_property
    def in_crop(self) -> np.ndarray:
        half = self.sim.cfg.scoring.crop_half_cells
        d = np.abs(self.centres - np.asarray(self.pose))
        return (d[:, 0] < half) & (d[:, 1] < half)

    @functools.cached_property
    def top_n(self) -> TopN:
        """The N policy slots (prediction-score order, de-duplicated, padded)."""
        return select_top_n(self.prediction, self.utility, self.centres, self.euclidean_m,
                            self.candidate & self.in_crop, self.resolution_m, self.sim.cfg.scoring)

    def path_to(self, k: int) -> np.ndarray | None:
        """Cells from the robot to frontier k's approach cell (from the field when it exists)."""
        goal = self.approach[k]
        if goal[0] < 0:
            return None
        if "field" in self.__dict__:
            return self.field.path_to(goal)
        p = astar(self.cost, self.pose, goal)
        return None if p is None else p.cells


@dataclass
class EpisodeLog:
    """What an episode leaves behind."""

    trajectory: list = field(default_factory=list)
    """Poses after every step, starting with the start: [(row, col), ...]."""
    iou_curve: list = field(default_factory=list)
    """(step, distance_m, iou) at every IoU evaluation."""
    goals: list = field(default_factory=list)
    """(step, frontier centre row, col) at every decision."""



def paper_reward(iou: float, remaining_budget: float, episode: EpisodeConfig) -> float:
    """The paper's reward of a state: max(0, IoU - 0.4) x 1000 + B_r (offset and weight from
    ``episode``)."""
    return (max(0.0, float(iou) - episode.reward_iou_offset) * episode.reward_iou_scale
            + float(remaining_budget))


def study_reward(iou: float, remaining_budget: float, episode: EpisodeConfig) -> float:
    """The user study's reward of a state: IoU x 1000 + B_r (no offset, no clipping)."""
    return float(iou) * episode.reward_iou_scale + float(remaining_budget)

class Simulator:
    """Exploration of one map by one robot.

    Args:
        m: the map.
        predictor: the global map predictor used for decisions and for the IoU.
        cfg: the configuration (sensor, planning, scoring, episode).
    """

    def __init__(self, m: Map, predictor: Predictor, cfg: Config = Config()):
        self.map = m
        self.predictor = predictor
        self.cfg = cfg
        self.lidar = Lidar(m.shape, cfg.lidar, cfg.grid)
        self.metric = IoUMetric(m.ground_truth, m.valid_space, cfg.metric,
                                predictor.wall_threshold, predictor.wall_rule)
        self.raycaster = FrontierRaycaster(m.shape, cfg.scoring, m.resolution_m)
        self.observed = new_observed_map(m.shape)
        exterior = m.exterior
        #: bool [H, W] cells the robot may not enter nor choose as frontiers (None: no such cell)
        self.keep_out = None if cfg.planning.exterior_drivable or not exterior.any() else exterior
        self.done = True
        self.end_reason: str | None = None

    # --- state -----------------------------------------------------------------------------
    def reset(self, start) -> None:
        r, c = int(start[0]), int(start[1])
        if self.map.ground_truth[r, c]:
            raise ValueError(f"start {(r, c)} is inside a wall of map {self.map.map_id}")
        self.observed = new_observed_map(self.map.shape)
        self.start = (r, c)
        self.pose = (r, c)
        self.remaining_budget = self.cfg.episode.budget_steps
        self.steps = 0
        self.decisions = 0
        self.distance_m = 0.0
        self.failed_goals: set = set()
        self.log = EpisodeLog(trajectory=[self.pose])
        self.done = False
        self.end_reason = None
        self.final_iou: float | None = None
        self._t0 = time.perf_counter()
        self.lidar.scan(self.map.ground_truth, self.observed, self.pose)

    def predict(self) -> tuple[np.ndarray, np.ndarray]:
        return self.predictor.predict(self.observed)

    def evaluate_iou(self, mean: np.ndarray | None = None) -> float:
        if mean is None:
            mean, _ = self.predict()
        iou = self.metric(mean, self.observed)
        self.log.iou_curve.append((self.steps, self.distance_m, iou))
        return iou

    def _end(self, reason: str, iou: float | None = None) -> None:
        self.done = True
        self.end_reason = reason
        self.final_iou = self.evaluate_iou() if iou is None else iou

    # --- decisions and driving -------------------------------------------------------------
    def _evaluate_state(self, require_reachable: bool = True) -> Decision | None:
        """Predict, evaluate the IoU, check termination; the Decision when the episode goes on.

        ``require_reachable=False`` (motion primitives) ends the episode for want of frontiers
        only when the observed map has none at all: a robot moved by compass steps may stand
        inside the planner's wall inflation, from where no frontier is "reachable" although the
        next move can take it out."""
        mean, variance = self.predict()
        iou = self.evaluate_iou(mean)
        if self.remaining_budget <= 0:
            self._end(END_BUDGET, iou)
            return None
        if iou >= self.cfg.episode.iou_stop:
            self._end(END_IOU, iou)
            return None
        d = Decision(self, mean, variance, iou)
        if not (d.candidate.any() if require_reachable else len(d)):
            self._end(END_NO_FRONTIER, iou)
            return None
        return d

    def decide(self) -> Decision | None:
        """Predict, score frontiers, check termination. Returns None when the episode ended."""
        if self.done:
            return None
        d = self._evaluate_state()
        if d is not None:
            self.decisions += 1
        return d

    def drive(self, decision: Decision, k: int) -> str:
        """Drive to frontier ``k`` of ``decision``; returns why the drive ended."""
        if not decision.candidate[k]:
            raise ValueError(f"frontier {k} is not a candidate of this decision")
        target = decision.centres[k]
        goal = decision.approach[k]
        self.log.goals.append((self.steps, int(target[0]), int(target[1])))
        path = decision.path_to(k)
        moved = False
        reason = DRIVE_UNREACHABLE
        if path is not None:
            reason, moved = self._follow(path, target, goal)
        if moved:
            self.failed_goals.clear()
        elif reason == DRIVE_UNREACHABLE:
            self.failed_goals.add((int(target[0]), int(target[1])))
        return reason

    def _within_tolerance(self, target) -> bool:
        d = np.hypot(self.pose[0] - target[0], self.pose[1] - target[1]) * self.map.resolution_m
        return d <= self.cfg.planning.goal_tolerance_m

    def _follow(self, path: np.ndarray, target, goal) -> tuple[str, bool]:
        cfg = self.cfg
        gt = self.map.ground_truth
        idx = 0
        moved = False
        k_iou = cfg.episode.iou_every_k_steps
        # a detour budget: optimistic paths through unknown space can keep getting blocked
        # by walls seen on the way; give up once the detour exceeds twice the first plan
        limit = cfg.planning.detour_factor * path_length(path) + cfg.planning.detour_slack_cells
        driven = 0.0
        while True:
            if self.remaining_budget <= 0:
                return DRIVE_ENDED, moved
            new_idx, _ = follow_path(path, idx, gt, cfg.planning.cells_per_step)
            if new_idx > idx:
                moved = True
                step_cells = path_length(path[idx:new_idx + 1])
                driven += step_cells
                self.distance_m += step_cells * self.map.resolution_m
                self.pose = (int(path[new_idx, 0]), int(path[new_idx, 1]))
            idx = new_idx
            self.remaining_budget -= 1
            self.steps += 1
            self.lidar.scan(gt, self.observed, self.pose)
            self.log.trajectory.append(self.pose)
            if k_iou and self.steps % k_iou == 0:
                if self.evaluate_iou() >= cfg.episode.iou_stop:
                    self._end(END_IOU, self.log.iou_curve[-1][2])
                    return DRIVE_ENDED, moved
            if self._within_tolerance(target) or idx == len(path) - 1:
                return DRIVE_REACHED, moved
            if self.remaining_budget <= 0:
                return DRIVE_ENDED, moved
            rest = path[idx:]
            if path_blocked(rest[1:], self.observed, cfg.planning.inflation_cells) or \
                    (gt[rest[1, 0], rest[1, 1]]):
                cost = cost_map(self.observed, cfg.planning, self.keep_out)
                reach = reachable_mask(cost, self.pose)
                tol = int(np.floor(cfg.planning.goal_tolerance_m / self.map.resolution_m))
                goal = approach_cells(reach, np.asarray([target]), tol)[0]
                if goal[0] < 0:
                    return DRIVE_UNREACHABLE, moved
                p = astar(cost, self.pose, goal)
                if p is None or driven + p.length_cells > limit:
                    return DRIVE_UNREACHABLE, moved
                path = p.cells
                idx = 0

    def move(self, dr: int, dc: int) -> tuple[bool, int]:
        """One motion-primitive step: walk the straight segment to ``pose + (dr, dc)`` cell by cell
        (major-axis stepping as the LiDAR beams), stopping before a wall, a diagonal squeeze, the
        exterior (``keep_out``) or the image border; then scan. Costs one budget unit. Returns (collided, newly seen cells).
        """
        gt = self.map.ground_truth
        H, W = gt.shape
        n = max(abs(dr), abs(dc))
        r0, c0 = self.pose
        pr, pc = r0, c0
        collided = False
        for i in range(1, n + 1):
            r = r0 + int(np.floor(i * dr / n + 0.5))
            c = c0 + int(np.floor(i * dc / n + 0.5))
            if not (0 <= r < H and 0 <= c < W) or gt[r, c] or (
                    r != pr and c != pc and gt[pr, c] and gt[r, pc]) or (
                    self.keep_out is not None and self.keep_out[r, c]):
                collided = True
                break
            self.distance_m += (np.sqrt(2.0) if (r != pr and c != pc) else 1.0) * self.map.resolution_m
            pr, pc = r, c
        self.pose = (pr, pc)
        self.remaining_budget -= 1
        self.steps += 1
        new = self.lidar.scan(gt, self.observed, self.pose).n_new
        self.log.trajectory.append(self.pose)
        return collided, new

    def check_termination(self) -> bool:
        """Evaluate the IoU and the frontiers now (the motion-primitive loop has no decisions);
        ends the episode when a termination condition holds. Returns ``self.done``."""
        if not self.done:
            self._evaluate_state(require_reachable=False)
        return self.done

    # --- results ---------------------------------------------------------------------------
    def finish(self) -> None:
        """End the episode now if it has not ended (e.g. a planner gave up)."""
        if not self.done:
            self._end(END_BUDGET if self.remaining_budget <= 0 else END_NO_FRONTIER)

    @property
    def reward(self) -> float:
        """The paper's reward: max(0, IoU - 0.4) * 1000 + B_r at the end, else 0."""
        if not self.done:
            return 0.0
        return paper_reward(self.final_iou, self.remaining_budget, self.cfg.episode)

    @property
    def reward_user_study(self) -> float:
        """The user-study reward: IoU * 1000 + B_r (no clipping)."""
        return study_reward(self.final_iou, self.remaining_budget, self.cfg.episode) \
            if self.done else 0.0

    def summary(self) -> dict:
        return {
            "map": self.map.map_id, "start_row": self.start[0], "start_col": self.start[1],
            "reward": self.reward, "reward_user_study": self.reward_user_study,
            "final_iou": self.final_iou, "coverage": coverage(self.observed, self.map.valid_space),
            "distance_m": self.distance_m, "steps": self.steps, "decisions": self.decisions,
            "remaining_budget": self.remaining_budget, "end_reason": self.end_reason,
            "wall_time_s": time.perf_counter() - self._t0,
        }
