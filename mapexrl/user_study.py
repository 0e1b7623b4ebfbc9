"""The user-study protocol (paper section III, SPEC section 10) and a playable study interface.

* Start sets: for each study map (the paper's Maps 1, 2 and 4) one set of starts for rounds 1 & 2
  (a participant plays the same start twice) and another for round 3. The paper changed the
  starts every three participants (13 participants); we draw :data:`GROUPS` = 5 starts per set,
  seeded, stored in the versioned ``mapexrl/data/user_study_starts_v1.json``.
* :class:`StudySession`: one study episode as plain logic (no browser): the observed map, the
  predicted mean map, the frontiers to choose from, the remaining budget and the live reward
  IoU x 1000 + B_r; :meth:`StudySession.choose` drives to a frontier and updates the maps, the
  episode ends as in the study (95 % IoU, budget spent, or no reachable frontier). A finished
  session is saved as JSON (map, start, every choice, trajectory, reward) under
  ``results/user_study/sessions/``; :func:`load_sessions` reads them back as Table I rows.
* :func:`draw_study_view`: the paper's Fig. 2 (predicted map above, observed map with orange
  frontiers below). :class:`StudyApp` wraps a session in ipywidgets for JupyterLab.
* :func:`study_episodes` / :func:`table1_rows`: MapEx or MapExRL on the study starts through
  the evaluation runner, scored with the study reward.
"""
from __future__ import annotations

import json
import time
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import REPO_ROOT, Config
from .maps import Map, sample_starts
from .simulator import Simulator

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
        predictor: the ensemble (or any :class:`~mapexrl.predictors.Predictor`).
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
        #: recorded with the session (give the spec, e.g. "ensemble", so that Table I can tell
        #: sessions played with different predictors apart)
        self.predictor_name = predictor_name or type(predictor).__name__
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
        return self.iou * 1000.0 + self.remaining_budget

    # --- what the person does -------------------------------------------------------------
    def choose(self, i: int) -> str:
        """Drive to frontier ``i`` (0..K-1 as in :attr:`frontiers`); the maps update; returns why
        the drive ended."""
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


def load_sessions(folder: str | Path = SESSIONS_DIR, maps_: dict[str, str] | None = None,
                  predictor: str | None = None, starts: dict | None = None,
                  budget: int | None = None, report: bool = False):
    """Finished sessions under ``folder`` as Table I rows (row = "Human (ours) R<round>").

    Left out: sessions the person stopped, and, when given, sessions on maps other than
    ``maps_`` ({map id: label}), with another predictor or budget, or from a start that is not in
    that round's start set (``starts`` as from :func:`load_study_starts`). With ``report``,
    prints how many were left out and why.
    """
    import pandas as pd
    rows, skipped = [], {}
    for p in sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []:
        try:
            rec = json.loads(p.read_text())
            rnd = int(rec["round"])
            why = None
            if not rec.get("done"):
                why = "not finished"
            elif rec.get("stopped") or rec.get("end_reason") == "stopped":
                why = "stopped by the person"
            elif maps_ is not None and rec["map"] not in maps_:
                why = "not a study map of this run"
            elif predictor is not None and rec.get("predictor") != predictor:
                why = "another predictor"
            elif budget is not None and int(rec.get("budget", -1)) != budget:
                why = "another budget"
            elif starts is not None and tuple(rec["start"]) not in {
                    tuple(map(int, c)) for c in starts[ROUND_SET[rnd]].get(rec["map"], [])}:
                why = "start not in the round's start set"
            if why:
                skipped[why] = skipped.get(why, 0) + 1
                continue
            label = maps_[rec["map"]] if maps_ is not None else rec["map_label"]
            rows.append({"row": f"Human (ours) R{rnd}", "map": label, "map_id": rec["map"],
                         "reward_user_study": float(rec["reward_user_study"]),
                         "participant": rec.get("participant", ""), "file": p.name})
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{p}: not a study session file ({exc})") from None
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


# --- drawing and the widget -----------------------------------------------------------------
def draw_study_view(session: StudySession, path: str | Path | None = None, width_in: float = 7.0):
    """The study screen (paper Fig. 2): predicted mean map above, observed map with the robot's
    path and the numbered orange frontiers below, budget and reward in the title."""
    from . import viz
    import matplotlib.pyplot as plt

    m = session.map
    h, w = m.size_m
    fig, axes = plt.subplots(2, 1, figsize=(width_in, width_in * 2 * h / w + 0.9))
    axes[0].imshow(1.0 - session.mean, cmap="gray", vmin=0, vmax=1, extent=(0, w, h, 0),
                   interpolation="nearest")
    axes[0].set_title("predicted map (ensemble mean)", fontsize=9)
    axes[0].set_xticks([])
    axes[0].set_yticks([])
    f = session.frontiers
    viz.draw_episode(axes[1], session.observed, trajectory=session.sim.log.trajectory,
                     frontiers=f, resolution_m=m.resolution_m,
                     title="observed map: choose the next frontier (orange)")
    for i, (r, c) in enumerate(f):
        axes[1].annotate(str(i), ((c + 0.5) * m.resolution_m, (r + 0.5) * m.resolution_m),
                         xytext=(3, 3), textcoords="offset points", fontsize=7, color="darkorange",
                         weight="bold")
    state = "episode over" + (f" ({session.sim.end_reason})" if session.done else "") \
        if session.done else f"{len(f)} frontiers"
    fig.suptitle(f"{session.map_label}, round {session.round}: budget left "
                 f"{session.remaining_budget} / {session.sim.cfg.episode.budget_steps}, IoU "
                 f"{session.iou:.3f}, reward {session.reward:.0f}; {state}", fontsize=9)
    fig.tight_layout()
    if path is not None:
        viz.save(fig, path)
    return fig


class StudyApp:
    """The study interface in JupyterLab: ``StudyApp(session).widget`` shows the two maps, one
    button per numbered frontier, the budget and the reward; the session is saved when it ends.
    """

    def __init__(self, session: StudySession, sessions_dir: str | Path = SESSIONS_DIR):
        import ipywidgets as W
        self.session = session
        self.sessions_dir = Path(sessions_dir)
        self.image = W.Image(format="png")
        self.status = W.HTML()
        self.buttons = W.HBox(layout=W.Layout(flex_flow="row wrap"))
        stop = W.Button(description="stop here", button_style="warning")
        stop.on_click(lambda _: self._stop())
        self.message = W.HTML()
        self.widget = W.VBox([self.status, self.image, W.Label("next frontier:"), self.buttons, stop,
                              self.message])
        self._busy = False
        self._refresh()

    def _png(self) -> bytes:
        import io
        import matplotlib.pyplot as plt
        fig = draw_study_view(self.session)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90)
        plt.close(fig)
        return buf.getvalue()

    def _refresh(self) -> None:
        import ipywidgets as W
        s = self.session
        self.image.value = self._png()
        if s.done:
            if s.saved_to is None:
                s.save(self.sessions_dir)
            self.buttons.children = ()
            if s.stopped:
                self.status.value = (f"<b>Stopped</b>: saved to {s.saved_to}, not counted in "
                                     f"Table I")
                return
            self.status.value = (f"<b>Episode over</b> ({s.sim.end_reason}): reward "
                                 f"<b>{s.reward:.0f}</b> (IoU {s.iou:.3f} x 1000 + budget left "
                                 f"{s.remaining_budget}); saved to {s.saved_to}")
            return
        self.status.value = (f"budget left <b>{s.remaining_budget}</b>, IoU {s.iou:.3f}, reward now "
                             f"<b>{s.reward:.0f}</b>")
        buttons = []
        n = len(s.choices)
        for i in range(len(s.frontiers)):
            b = W.Button(description=str(i), layout=W.Layout(width="42px"),
                         style={"button_color": "orange"})
            # a click belongs to the decision it was shown for: queued clicks are ignored
            b.on_click(lambda _, i=i, n=n: self._choose(i, n))
            buttons.append(b)
        self.buttons.children = tuple(buttons)

    def _choose(self, i: int, n_choices: int | None = None) -> None:
        if self._busy or (n_choices is not None and n_choices != len(self.session.choices)):
            return
        self._busy = True
        try:
            for b in self.buttons.children:
                b.disabled = True
            reason = self.session.choose(i)
            self.message.value = ("" if reason == "reached" else
                                  f"the drive to frontier {i} ended: {reason}")
            self._refresh()
        except Exception as exc:  # shown in the interface, not lost in the widget log
            self.message.value = f"<span style='color:red'>error: {type(exc).__name__}: {exc}</span>"
        finally:
            self._busy = False

    def _stop(self) -> None:
        try:
            if not self.session.done:
                self.session.give_up()
            self._refresh()
        except Exception as exc:
            self.message.value = f"<span style='color:red'>error: {type(exc).__name__}: {exc}</span>"
