"""The user-study protocol (paper section III, SPEC section 10) and a playable study interface.

* Start sets: for each study map (the paper's Maps 1, 2 and 4) one set of starts for rounds 1 & 2
  (a participant plays the same start twice) and another for round 3. The paper changed the
  starts every three participants (13 participants); we draw :data:`GROUPS` = 5 starts per set,
  seeded, stored in the versioned ``mapexrl/data/user_study_starts_v1.json``.
* :class:`StudySession`: one study episode as plain logic (no browser): the observed map, the
  predicted mean map, the frontiers to choose from, the remaining budget and the live reward
  IoU x 1000 + B_r; :meth:`StudySession.choose` drives to a frontier and updates the maps, the
  episode ends as in the study (95 % IoU, budget spent, or no reachable frontier). A finished
  session is saved as JSON (map, start, predictor, every choice, trajectory, reward) under
  ``results/user_study/sessions/`` (ignored by git: playing changes no committed file).
* :class:`Table1Filter` / :func:`load_sessions`: which saved sessions Table I counts, and why
  the others are left out; the notebook, the interface and the tests use the same filter.
* :class:`StudyApp`: the session as one screen in JupyterLab (docs/user_study.md): status bar,
  the predicted and the observed map (drawn by :mod:`mapexrl.study_view`), a click on a frontier
  drives there (ipyevents), number buttons as a keyboard-friendly fallback, a confirmed "stop
  here", an end screen. :func:`warm_up` runs the predictor and the compiled kernels first, so
  that the first click is as quick as the others.
* :func:`study_episodes` / :func:`table1_rows`: MapEx or MapExRL on the study starts through
  the evaluation runner, scored with the study reward.
"""
from __future__ import annotations

import json
import secrets
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import REPO_ROOT, Config
from .maps import Map, sample_starts
from .simulator import Simulator, study_reward

#: the study maps as (index in the test split, label): the paper's Map 1, Map 2 and Map 4
STUDY_MAPS = ((0, "Map 1"), (1, "Map 2"), (3, "Map 4"))
#: start positions per set (the paper changed the starts every 3 of its 13 participants)
GROUPS = 5
STUDY_SEED = 20250302
STARTS_VERSION = 1
SESSIONS_DIR = REPO_ROOT / "results" / "user_study" / "sessions"
#: the start set of each round
ROUND_SET = {1: "rounds_1_2", 2: "rounds_1_2", 3: "round_3"}


def study_maps(test_maps: Sequence[Map]) -> list[tuple[Map, str]]:
    """(map, label) of the study maps, picked by position from the test split (KTH or stand-ins)."""
    if len(test_maps) < 5:
        raise ValueError(f"the user study needs the 5 test maps (Map 1..5), got {len(test_maps)}")
    return [(test_maps[i], label) for i, label in STUDY_MAPS]


def starts_file(version: int = STARTS_VERSION) -> Path:
    return Path(str(resources.files("mapexrl.data").joinpath(f"user_study_starts_v{version}.json")))


def draw_study_starts(maps_: Sequence[Map], groups: int = GROUPS, seed: int = STUDY_SEED,
                      cfg: Config = Config()) -> dict:
    """{set name: {map id: [[row, col], ...]}}: ``groups`` starts for rounds 1 & 2 and another
    ``groups`` for round 3, all distinct (one draw of 2 x groups, split in two)."""
    out: dict = {"rounds_1_2": {}, "round_3": {}}
    for m in maps_:
        sub = int.from_bytes(m.map_id.encode()[:8].ljust(8, b"\0"), "little") % (2 ** 31)
        cells = sample_starts(m, 2 * groups, seed=seed + sub, cfg=cfg.starts).tolist()
        out["rounds_1_2"][m.map_id] = cells[:groups]
        out["round_3"][m.map_id] = cells[groups:]
    return out


def load_study_starts(maps_: Sequence[Map], groups: int = GROUPS, seed: int = STUDY_SEED,
                      version: int = STARTS_VERSION) -> dict:
    """Study starts: the versioned file where it lists a map, drawn with ``seed`` otherwise."""
    path = starts_file(version)
    stored = json.loads(path.read_text())["sets"] if path.exists() else {}
    missing = [m for m in maps_ if any(m.map_id not in stored.get(name, {}) for name in ROUND_SET.values())]
    drawn = draw_study_starts(missing, groups, seed) if missing else {}
    out: dict = {}
    for name in ("rounds_1_2", "round_3"):
        out[name] = {}
        for m in maps_:
            src = drawn if m in missing else stored
            cells = np.asarray(src[name][m.map_id], dtype=np.int64)
            if len(cells) < groups:
                raise ValueError(f"{path}: {len(cells)} study starts of map {m.map_id} in set "
                                 f"{name}, {groups} asked for")
            cells = cells[:groups]
            bad = [tuple(c) for c in cells if m.ground_truth[c[0], c[1]] or not m.rooms[c[0], c[1]]]
            if bad:
                raise ValueError(f"{path}: study starts {bad[:3]} of map {m.map_id} are not free "
                                 f"room cells; the map differs from the one they were drawn on")
            out[name][m.map_id] = cells
    return out


# --- one study episode ----------------------------------------------------------------------
class StudySession:
    """One user-study episode, driven by choices of frontiers.

    Args:
        m: the map.
        predictor: the ensemble (or any :class:`~mapexrl.predictors.Predictor`); its ``name``
            is recorded with the session (Table I counts the sessions of its predictor).
        start: (row, col) start cell.
        round_: study round (1, 2 or 3), recorded with the session.
        participant: a name or code, recorded with the session.
        map_label: e.g. ``"Map 1"`` (defaults to the paper's name of the map).
    """

    def __init__(self, m: Map, predictor, start, round_: int = 1, participant: str = "anonymous",
                 map_label: str | None = None, cfg: Config = Config(),
                 predictor_name: str | None = None):
        if round_ not in ROUND_SET:
            raise ValueError(f"round must be 1, 2 or 3, got {round_!r}")
        self.map = m
        self.map_label = map_label or m.paper_name or m.map_id
        self.round = int(round_)
        self.participant = str(participant)
        #: recorded with the session, so that Table I can tell sessions played with different
        #: predictors apart: the predictor's own name (e.g. "ensemble", "ensemble:DIR")
        self.predictor_name = predictor_name or getattr(predictor, "name", type(predictor).__name__)
        self.sim = Simulator(m, predictor, cfg)
        self.sim.reset(start)
        self.choices: list[dict] = []
        self.started_at = time.time()
        self.stopped = False
        self._final_mean: np.ndarray | None = None
        self.decision = self.sim.decide()
        self.saved_to: Path | None = None

    # --- what the person sees -------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.sim.done

    @property
    def observed(self) -> np.ndarray:
        return self.sim.observed

    @property
    def mean(self) -> np.ndarray:
        """The predicted mean map shown above the observed one (of the latest decision)."""
        if self.decision is not None:
            return self.decision.mean
        if self._final_mean is None:  # once, at the end
            self._final_mean = self.sim.predict()[0]
        return self._final_mean

    @property
    def candidates(self) -> np.ndarray:
        """Indices (into the decision's frontiers) of the frontiers the person may choose."""
        if self.decision is None:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self.decision.candidate)

    @property
    def frontiers(self) -> np.ndarray:
        """[K, 2] (row, col) centres of the frontiers on offer, numbered 0..K-1 in the view."""
        if self.decision is None:
            return np.zeros((0, 2), dtype=np.int64)
        return self.decision.centres[self.candidates]

    @property
    def iou(self) -> float:
        return float(self.sim.final_iou if self.done else self.decision.iou)

    @property
    def remaining_budget(self) -> int:
        return int(self.sim.remaining_budget)

    @property
    def reward(self) -> float:
        """The study reward IoU x 1000 + B_r, of the current state (final once done)."""
        return study_reward(self.iou, self.remaining_budget, self.sim.cfg.episode)

    # --- what the person does -------------------------------------------------------------
    def choose(self, i: int, on_drive=None) -> str:
        """Drive to frontier ``i`` (0..K-1 as in :attr:`frontiers`); the maps update; returns why
        the drive ended. ``on_drive(reason)`` is called after the drive, before the next
        prediction (the interface shows the observed map then)."""
        if self.done:
            raise RuntimeError("the episode has ended; start a new session")
        cand = self.candidates
        if not 0 <= int(i) < len(cand):
            raise ValueError(f"frontier {i} is not on offer (0..{len(cand) - 1})")
        k = int(cand[int(i)])
        target = self.decision.centres[k]
        entry = {"decision": len(self.choices), "frontier": [int(target[0]), int(target[1])],
                 "offered": int(len(cand)), "pose": list(map(int, self.sim.pose)),
                 "remaining_budget": self.remaining_budget, "iou": float(self.decision.iou),
                 "time_s": round(time.time() - self.started_at, 2)}
        reason = self.sim.drive(self.decision, k)
        entry["drive"] = reason
        self.choices.append(entry)
        if on_drive is not None:
            on_drive(reason)
        self.decision = self.sim.decide()
        return reason

    def click(self, row: float, col: float, radius_m: float = 3.0) -> int | None:
        """The frontier nearest a click at (row, col) in cells, if within ``radius_m``."""
        f = self.frontiers
        if not len(f):
            return None
        d = np.hypot(f[:, 0] - row, f[:, 1] - col) * self.map.resolution_m
        i = int(np.argmin(d))
        return i if d[i] <= radius_m else None

    def give_up(self) -> None:
        """The person stops (withdraws). The episode ends with ``end_reason = "stopped"``; such a
        session is saved but left out of Table I (stopping early would keep the unspent budget,
        so it must not score)."""
        if not self.done:
            self.sim.finish()
            self.sim.end_reason = "stopped"
            self.stopped = True
        self.decision = None

    # --- record ---------------------------------------------------------------------------
    def record(self) -> dict:
        s = self.sim
        return {"participant": self.participant, "round": self.round, "map": self.map.map_id,
                "map_label": self.map_label, "start": list(map(int, s.start)),
                "budget": int(s.cfg.episode.budget_steps), "predictor": self.predictor_name,
                "choices": self.choices, "trajectory": [list(map(int, p)) for p in s.log.trajectory],
                "done": bool(self.done), "stopped": self.stopped, "end_reason": s.end_reason,
                "final_iou": None if s.final_iou is None else float(s.final_iou),
                "remaining_budget": self.remaining_budget,
                "reward_user_study": float(s.reward_user_study) if self.done else None,
                "distance_m": float(s.distance_m),
                "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}

    def save(self, folder: str | Path = SESSIONS_DIR) -> Path:
        """Write the finished session as JSON (atomically); returns its path."""
        from .artifacts import atomic_write as _atomic_write
        if not self.done:
            raise RuntimeError("the session is not finished; play on or call give_up() first")
        folder = Path(folder)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in self.participant)
        path = folder / f"{stamp}_{safe}_{self.map.map_id}_r{self.round}.json"
        n = 1
        while path.exists():
            path = folder / f"{stamp}_{safe}_{self.map.map_id}_r{self.round}_{n}.json"
            n += 1
        rec = self.record()
        _atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(rec, indent=1)))
        self.saved_to = path
        return path


@dataclass(frozen=True)
class Table1Filter:
    """Which finished sessions Table I counts. A field left None accepts anything.

    Attributes:
        maps_: {map id: label} of the study maps of the run.
        predictor: the predictor's name (as recorded by :class:`StudySession`).
        starts: the start sets, as from :func:`load_study_starts`.
        budget: the episode budget (steps).
    """

    maps_: dict | None = None
    predictor: str | None = None
    starts: dict | None = None
    budget: int | None = None

    def why_not(self, rec: dict) -> str | None:
        """Why the session record ``rec`` is left out of Table I; None when it counts."""
        if not rec.get("done"):
            return "not finished"
        if rec.get("stopped") or rec.get("end_reason") == "stopped":
            return "stopped by the person"
        if self.maps_ is not None and rec["map"] not in self.maps_:
            return "not a study map of this run"
        if self.predictor is not None and rec.get("predictor") != self.predictor:
            return f"played with another predictor ({rec.get('predictor')!r}, Table I uses {self.predictor!r})"
        if self.budget is not None and int(rec.get("budget", -1)) != self.budget:
            return f"another budget ({rec.get('budget')}, Table I uses {self.budget})"
        if self.starts is not None and tuple(rec["start"]) not in {
                tuple(map(int, c)) for c in self.starts[ROUND_SET[int(rec["round"])]].get(rec["map"], [])}:
            return "the start is not in the round's start set"
        return None

    def label(self, rec: dict) -> str:
        """Table I's label of the session's map."""
        return self.maps_[rec["map"]] if self.maps_ is not None else rec["map_label"]


def table1_filter(smaps: Sequence[tuple[Map, str]], predictor: str = "ensemble",
                  groups: int = GROUPS, cfg: Config = Config()) -> Table1Filter:
    """The filter of Table I for the study maps ``smaps`` ((map, label) as from
    :func:`study_maps`), the predictor named ``predictor`` and ``groups`` starts per set."""
    return Table1Filter({m.map_id: label for m, label in smaps}, predictor,
                        load_study_starts([m for m, _ in smaps], groups=groups),
                        cfg.episode.budget_steps)


def _read_session(path: Path) -> dict:
    try:
        rec = json.loads(path.read_text())
        int(rec["round"]), rec["map"], rec["start"]  # the fields every filter reads
        return rec
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a study session file ({exc})") from None


def load_sessions(folder: str | Path = SESSIONS_DIR, maps_: dict[str, str] | None = None,
                  predictor: str | None = None, starts: dict | None = None,
                  budget: int | None = None, report: bool = False,
                  table1: Table1Filter | None = None):
    """Finished sessions under ``folder`` as Table I rows (row = "Human (ours) R<round>").

    Left out (see :meth:`Table1Filter.why_not`): unfinished sessions, sessions the person
    stopped, and those the filter rejects: ``table1``, else one made of ``maps_`` ({map id:
    label}), ``predictor``, ``starts`` (as from :func:`load_study_starts`) and ``budget``. With
    ``report``, prints how many were left out and why.
    """
    import pandas as pd
    filt = table1 or Table1Filter(maps_, predictor, starts, budget)
    rows, skipped = [], {}
    for p in sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []:
        rec = _read_session(p)
        why = filt.why_not(rec)
        if why:
            skipped[why] = skipped.get(why, 0) + 1
            continue
        try:
            reward = float(rec["reward_user_study"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{p}: not a study session file ({exc})") from None
        rows.append({"row": f"Human (ours) R{int(rec['round'])}", "map": filt.label(rec),
                     "map_id": rec["map"], "reward_user_study": reward,
                     "participant": rec.get("participant", ""), "file": p.name})
    if report and skipped:
        print("sessions left out: " + ", ".join(f"{n} ({why})" for why, n in skipped.items()))
    return pd.DataFrame(rows, columns=["row", "map", "map_id", "reward_user_study", "participant",
                                       "file"])


#: Table I's name of each start set
SET_LABEL = {"rounds_1_2": "R1&2", "round_3": "R3"}


def study_episodes(methods: Sequence[str], starts: dict, seed: int = STUDY_SEED) -> dict:
    """{set name: [evaluation Episode]} for ``methods`` from the study starts, to be run with
    :func:`mapexrl.evaluation.evaluate`, **one episodes folder per set** (the two sets' episodes
    have the same keys). A deterministic method plays each start once, as the paper's MapEx rows
    do."""
    from .evaluation import episodes_for
    return {name: episodes_for(methods, starts[name], seed=seed) for name in SET_LABEL}


def table1_rows(rows, set_name: str, labels: dict[str, str]):
    """Evaluation rows of one start set as Table I rows: ``row`` = "<method> R1&2" or
    "<method> R3", ``map`` = the map's label (e.g. "Map 4")."""
    out = rows[["method", "map", "start_index", "reward_user_study", "final_iou",
                "remaining_budget", "end_reason"]].copy()
    from .evaluation import row_key
    out["key"] = [row_key(r) for r in out.itertuples()]
    out["map_id"] = out["map"]
    out["map"] = out["map_id"].map(lambda m: labels.get(m, m))
    out["row"] = out["method"] + " " + SET_LABEL[set_name]
    out["set"] = set_name
    return out.reset_index(drop=True)


# --- the playable interface -----------------------------------------------------------------
#: why an episode ended, as the person reads it
END_TEXT = {"iou": "the predicted map reached {iou_stop:.0%} IoU", "budget": "the budget is spent",
            "no_frontier": "no reachable frontier is left", "stopped": "you stopped it"}


#: torch threads while the interface predicts: one network run on Map 1 took 0.1 s on one
#: thread and 4 s on two, on the 2-core machine with other jobs running (two threads wait on each
#: other for cores); the number of threads elsewhere in the process is left as it was
STUDY_TORCH_THREADS = 1


@contextmanager
def _torch_threads(n: int):
    torch = sys.modules.get("torch")  # only when a predictor has loaded it
    if torch is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def warm_up(session: StudySession) -> float:
    """Run the predictor and every compiled kernel of a decision and a drive once, on a
    throwaway copy of the session's start, and draw a map once, so that the person's first click
    is as quick as the later ones (the first network runs and kernel loads take seconds).
    Returns the seconds it took."""
    with _torch_threads(STUDY_TORCH_THREADS):
        return _warm_up(session)


def _warm_up(session: StudySession) -> float:
    from . import study_view as view
    t = time.perf_counter()
    sim = Simulator(session.map, session.sim.predictor, session.sim.cfg)
    sim.reset(session.sim.start)
    d = sim.decide()
    if d is not None and d.candidate.any():
        k = int(np.flatnonzero(d.candidate)[0])
        _ = d.path_m
        sim.drive(d, k)
        sim.decide()
    for _ in range(2):  # the network's first runs on a map size are slow; a few settle it
        session.sim.predictor.predict(session.observed)
    view.map_html(view.observed_rgb(session.observed), view.fit_layout(session.map.shape),
                  frontiers=session.frontiers[:1])
    return time.perf_counter() - t


def _protocol_filter(session: StudySession) -> Table1Filter:
    """Table I's filter for a session played outside notebook 05 (e.g. the README snippet):
    the paper profile's predictor and budget, the session's map if it is a study map."""
    study_labels = {label for _, label in STUDY_MAPS}
    m = session.map
    maps_ = {m.map_id: session.map_label} if session.map_label in study_labels else {}
    return Table1Filter(maps_, "ensemble", load_study_starts([m]), Config().episode.budget_steps)


class StudyApp:
    """The study interface in JupyterLab: ``StudyApp(session).widget`` is one screen that fits
    1280 x 720: the status bar (map, round, budget, IoU, the reward and its formula, what to do
    now) with the messages beside it, the predicted and the observed map side by side (or
    stacked for long maps), a click on a numbered frontier of the observed map drives there,
    number buttons below as a keyboard-friendly fallback. The finished session is saved and
    the screen says whether Table I counts it.

    Args:
        session: the episode to play.
        sessions_dir: where the finished session is saved (git ignores the default).
        table1: the filter of Table I that the end screen checks the session against (default:
            the paper profile's, as notebook 05 applies it).
        screen: the browser window (px) the layout is made for.
        warm: run :func:`warm_up` first.
    """

    def __init__(self, session: StudySession, sessions_dir: str | Path = SESSIONS_DIR,
                 table1: Table1Filter | None = None, screen: tuple[int, int] | None = None,
                 warm: bool = True):
        import ipywidgets as W
        from ipyevents import Event
        from . import study_view as view
        self.session = session
        self.sessions_dir = Path(sessions_dir)
        self.table1 = table1
        self.view = view
        self.layout = view.fit_layout(session.map.shape, screen or view.SCREEN)
        self.warm_s = warm_up(session) if warm else 0.0
        #: kernel-side seconds from a click to the redrawn screen, one per choice
        self.timings: list[float] = []
        self.uid = "mx" + secrets.token_hex(4)
        self._busy = False
        self._message = ""
        self._counted: str = ""

        self.status = W.HTML(layout=W.Layout(flex="1 1 480px", min_width="0"))
        self.message = W.HTML(layout=W.Layout(flex="1 1 340px", min_width="0"))
        self.stop = W.Button(description="Stop here…", tooltip="end this episode now (asks first)",
                             layout=W.Layout(width="150px"))
        self.stop.add_class("mx-stop")
        self.stop.on_click(lambda _: self._ask_stop())
        yes = W.Button(description="Yes, stop", button_style="danger", layout=W.Layout(width="100px"))
        no = W.Button(description="Keep playing", layout=W.Layout(width="110px"))
        yes.on_click(lambda _: self._stop())
        no.on_click(lambda _: self._cancel_stop())
        self.confirm = W.VBox([W.HTML("<b>Stop now?</b> The session is saved<br>but not counted in "
                                      "Table I."), W.HBox([yes, no])],
                              layout=W.Layout(display="none"))
        self.confirm_yes, self.confirm_no = yes, no
        self.predicted = W.HTML()
        self.observed_map = W.HTML()
        self.events = Event(source=self.observed_map, watched_events=["click"])
        self.events.on_dom_event(self._on_click)
        self.buttons = W.HBox(layout=W.Layout(flex_flow="row wrap"))
        self.caption = W.HTML("<div class='mx-cap'>What the robot has seen: click a frontier</div>")
        panel = W.Layout(flex=f"0 1 {self.layout.width}px", min_width="0")
        what = "mean of the ensemble" if session.predictor_name.startswith("ensemble") else \
            f"predictor {session.predictor_name}"
        pred_box = W.VBox([W.HTML(f"<div class='mx-cap'>Predicted map ({what})</div>"),
                           self.predicted], layout=panel)
        obs_box = W.VBox([self.caption, self.observed_map], layout=panel)
        maps = (W.HBox if self.layout.side_by_side else W.VBox)([pred_box, obs_box])
        maps.add_class("mx-maps")
        top = W.HBox([self.status, self.message, W.VBox([self.stop, self.confirm])],
                     layout=W.Layout(align_items="flex-start"))
        top.add_class("mx-top")
        self.number_row = W.HBox([W.HTML("or choose by number:&nbsp;"), self.buttons],
                                 layout=W.Layout(align_items="center"))
        self.widget = W.VBox([top, maps, self.number_row])
        self.widget.add_class("mx-app")
        self.widget.add_class(self.uid)
        self._refresh()

    # --- drawing ----------------------------------------------------------------------------
    def _tooltips(self) -> tuple[list[str], list[int]]:
        """Tooltip text and estimated budget steps of each frontier on offer."""
        s = self.session
        d = s.decision
        step_m = s.sim.cfg.planning.cells_per_step * s.map.resolution_m
        tips, steps = [], []
        for j, k in enumerate(s.candidates):
            dist = float(d.path_m[k])
            n = int(np.ceil(dist / step_m)) if np.isfinite(dist) else -1
            steps.append(n)
            tips.append(f"Frontier {j + 1}: about {dist:.0f} m along the planned path, "
                        f"about {n} steps of budget. The plan goes through unseen space: "
                        f"a wall found on the way can make it longer or unreachable.")
        return tips, steps

    def _status_html(self, state: str, pill: str) -> str:
        s = self.session
        budget = s.sim.cfg.episode.budget_steps
        who = f" · {s.participant}" if s.participant != "anonymous" else ""
        reward_word = "Final reward" if s.done else "Reward now"
        return (f"<div class='mx-status' data-state='{state}' data-choices='{len(s.choices)}' "
                f"data-budget='{s.remaining_budget}' style='font-size:14px;line-height:1.5'>"
                f"<div style='font-size:16px;font-weight:600'>{s.map_label} · round {s.round}{who}</div>"
                f"<div>Budget left <b>{s.remaining_budget}</b> / {budget} steps "
                f"<progress value='{s.remaining_budget}' max='{budget}' style='width:90px;"
                f"vertical-align:middle'></progress> · IoU <b>{s.iou:.3f}</b> · decision "
                f"{len(s.choices) + (0 if s.done else 1)}</div>"
                f"<div>{reward_word} <b>{s.reward:.0f}</b> = IoU × 1000 + budget left "
                f"<span style='color:#555'>(each step costs 1; a move pays off when the IoU gains "
                f"more)</span></div>"
                f"<div class='mx-pill' style='margin-top:3px;padding:2px 8px;border-radius:4px;"
                f"background:{'#e3f2fd' if state != 'over' else '#fff3e0'};display:inline-block'>"
                f"{pill}</div></div>")

    def _refresh(self) -> None:
        view, s = self.view, self.session
        self.predicted.value = view.map_html(view.mean_rgb(s.mean), self.layout,
                                             trajectory=s.sim.log.trajectory, css_class="mx-pred")
        if s.done:
            self._finish()
            return
        tips, steps = self._tooltips()
        d = s.decision
        fcells = np.isin(d.frontiers.labels, s.candidates + 1)
        prefix = f"{self.uid}-{len(s.choices)}"
        html = view.map_html(view.observed_rgb(s.observed, fcells), self.layout,
                             trajectory=s.sim.log.trajectory, frontiers=s.frontiers, tooltips=tips,
                             id_prefix=prefix, css_class="mx-obs")
        for k, n in enumerate(steps):  # the estimated cost, for people and for the browser test
            html = html.replace(f'data-frontier="{k}"', f'data-frontier="{k}" data-steps="{n}"', 1)
        self.observed_map.value = view.style_css(self.uid, len(steps)) + html
        self.status.value = self._status_html(
            "ready", "Your turn: click an orange frontier on the map of what the robot has seen "
                     "(or its number below).")
        self.message.value = self._message_html()
        buttons = []
        for k, tip in enumerate(tips):
            b = _number_button(str(k + 1), tip)
            b.add_class(f"mx-b{k}")
            b.on_click(lambda _, k=k, n=len(s.choices): self.choose(k, n))
            buttons.append(b)
        self.buttons.children = tuple(buttons)
        self.stop.disabled = False

    def _message_html(self) -> str:
        tip = ("<span style='color:#555'>Point at a frontier to see how far it is. The episode "
               "ends at {:.0%} IoU, when the budget is spent or when no frontier is left. Hide the "
               "file browser (Ctrl+B) for full-size maps.</span>").format(
                   self.session.sim.cfg.episode.iou_stop)
        return (f"<div class='mx-message' style='font-size:14px;line-height:1.4'>"
                f"{self._message or tip}</div>"
                f"<div style='margin-top:4px'>{self.view.legend_html()}</div>")

    def _finish(self) -> None:
        s = self.session
        if s.saved_to is None:
            s.save(self.sessions_dir)
            why = (self.table1 or _protocol_filter(s)).why_not(s.record())
            row = f"Human (ours) R{s.round}, {s.map_label}"
            self._counted = (f"It counts in Table I (row {row}); run notebook 05 again to see it."
                             if why is None else f"It is not counted in Table I: {why}.")
        reason = END_TEXT.get(s.sim.end_reason, s.sim.end_reason or "").format(
            iou_stop=s.sim.cfg.episode.iou_stop)
        self.observed_map.value = self.view.style_css(self.uid, 0) + self.view.map_html(
            self.view.observed_rgb(s.observed), self.layout, trajectory=s.sim.log.trajectory,
            css_class="mx-obs mx-over")
        if s.stopped:
            pill = "<b>Episode over</b>: you stopped it. A stopped session does not count."
        else:
            pill = (f"<b>Episode over</b>: {reason}. Final reward <b>{s.reward:.0f}</b> = IoU "
                    f"{s.iou:.3f} × 1000 + {s.remaining_budget} budget left.")
        self.status.value = self._status_html("over", pill)
        try:
            shown = s.saved_to.relative_to(REPO_ROOT)
        except ValueError:
            shown = s.saved_to
        self._message = (f"{self._message}<br>" if self._message else "") + \
            f"Saved as <code>{shown}</code>. {self._counted}"
        self.message.value = self._message_html()
        for b in self.buttons.children:
            b.disabled = True
        self.stop.disabled = True
        self.confirm.layout.display = "none"
        self.caption.value = "<div class='mx-cap'>What the robot has seen</div>"
        self.number_row.layout.display = "none"

    # --- what the person does ---------------------------------------------------------------
    def _on_click(self, event: dict) -> None:
        """A click on the observed map: the element ids name the decision and the frontier."""
        target = (event.get("target") or {}).get("id") or ""
        parts = target.split("-")
        if len(parts) == 4 and parts[0] == self.uid:
            self.choose(int(parts[2]), int(parts[1]))
        elif not (self._busy or self.session.done):
            self._message = "Click on an orange frontier (its dot or its number) to drive there."
            self.message.value = self._message_html()

    def choose(self, k: int, n_choices: int | None = None) -> None:
        """Drive to frontier ``k`` (0-based; shown as k + 1). A click that belongs to an earlier
        decision (``n_choices`` choices made when it was shown), one during a drive and one
        after the end are ignored."""
        s = self.session
        if self._busy or s.done or (n_choices is not None and n_choices != len(s.choices)):
            return
        self._busy = True
        t = time.perf_counter()
        try:
            self.widget.add_class("mx-busy")
            for b in self.buttons.children:
                b.disabled = True
            self.stop.disabled = True
            self.status.value = self._status_html(
                "busy", f"<span class='mx-spinner'></span> Driving to frontier {k + 1}…")
            before = s.remaining_budget
            with _torch_threads(STUDY_TORCH_THREADS):
                reason = s.choose(k, on_drive=lambda _: self._show_drive(k))
                self._message = self._drive_text(k, reason, before - s.remaining_budget)
                self._refresh()
        except Exception as exc:  # shown in the interface, not lost in the widget log
            self._message = (f"<span style='color:#b71c1c'>Something went wrong: {exc}. The "
                             f"choices so far are kept; try another frontier.</span>")
            self.message.value = self._message_html()
        finally:
            self.timings.append(time.perf_counter() - t)
            self._busy = False
            self.widget.remove_class("mx-busy")

    @staticmethod
    def _drive_text(k: int, reason: str, used: int) -> str:
        """How the drive to frontier ``k`` went, as the person reads it."""
        if reason == "reached":
            return f"Reached frontier {k + 1} ({used} steps)."
        if reason == "unreachable":
            return (f"Frontier {k + 1} could not be reached: a wall the robot had not seen "
                    f"blocks the way. The attempt used {used} steps.")
        return f"The episode ended on the way to frontier {k + 1} ({used} steps)."

    def _show_drive(self, k: int) -> None:
        """The observed map right after the drive, while the network predicts the next map."""
        view, s = self.view, self.session
        self.observed_map.value = view.style_css(self.uid, 0) + view.map_html(
            view.observed_rgb(s.observed), self.layout, trajectory=s.sim.log.trajectory,
            css_class="mx-obs")
        self.status.value = self._status_html(
            "busy", f"<span class='mx-spinner'></span> Arrived near frontier {k + 1}; predicting "
                    f"the map…")

    def _ask_stop(self) -> None:
        if not self.session.done:
            self.confirm.layout.display = "flex"
            self.stop.disabled = True

    def _cancel_stop(self) -> None:
        self.confirm.layout.display = "none"
        self.stop.disabled = self.session.done

    def _stop(self) -> None:
        if self._busy or self.session.done:
            return
        self.session.give_up()
        self._message = "You stopped the episode."
        with _torch_threads(STUDY_TORCH_THREADS):
            self._refresh()


def _number_button(text: str, tooltip: str):
    """A number button of the fallback row."""
    import ipywidgets as W
    return W.Button(description=text, tooltip=tooltip, layout=W.Layout(width="40px"),
                    style={"button_color": "#ffb74d", "font_weight": "bold"})
