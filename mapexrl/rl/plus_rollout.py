"""MapExRL+ (rollout): one step of approximate policy iteration on the best-utility rule
(issue 15; docs/deviations.md, "MapExRL+ (rollout)").

The SAC and DQN learners of :mod:`mapexrl.rl.plus` never left the rule: from sampled returns,
whose spread is larger than the worth of one choice, they could not tell a better frontier from
a lucky one. This learner asks the simulator instead. On the training maps, at every decision of an epsilon-rule episode,
it drives to each frontier on offer and then follows the rule to the episode's end: the exact
return ``G(s, k)`` of "take k, then the rule" (the simulator is deterministic, so there is no
noise in it; every term of the paper's reward is in it, the IoU >= 0.95 stop included; only the
first ensemble member predicts inside the rollouts, ``RolloutConfig.rollout_members``). The
advantage ``A(s, k) = G(s, k) - G(s, rule's frontier)`` is then fitted by the per-slot head of
:class:`~mapexrl.rl.plus_nets.SlotQNet` (the same head as the DQN fallback: one value per slot
from ``[slot features, validity, map features, B_r]``), with a loss on ``q_k - q_rule`` so that
the state's own value cancels. The policy takes ``argmax_k q_k + bonus * [k is the rule's]``:
it leaves the rule only where the fitted advantage exceeds ``bonus``, chosen on the validation
plans (never a test map); the training length by the one-step gain on held-out episodes.
Tried in session 11 and not adopted (results/plus_rollout/): it left the rule and lost on
validation.

The commands (``collect`` resumes where it stopped: one file per finished episode; ``fit``
reads every file of its folders; ``summary`` tabulates fitted runs)::

    python -m mapexrl.rl.plus_rollout collect --out work/rollout --episodes 48 --worker 0 --workers 2
    python -m mapexrl.rl.plus_rollout fit mapexrl_plus --data work/rollout --out weights/rollout/mapexrl_plus
    python -m mapexrl.rl.plus_rollout fit no_pred_plus --data work/rollout --out weights/rollout/no_pred_plus

One collection serves both variants: each decision stores the MapExRL+ and the No-Pred+
observations and the returns of the union of their slots.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..artifacts import POLICY_ROOT, code_version
from ..config import Config
from ..maps import Map
from ..planners import Planner, UtilityGreedy, best_utility_frontier, run_episode
from ..progress import tqdm
from ..registry import predictor_factory
from ..simulator import Simulator
from ..starts import draw_eval_starts
from ..tables import mean_ci
from .plus import PlusConfig, check_not_test, rule_slot, training_maps, validation_maps
from .plus_nets import SlotQNet, as_tensors, masked
from .policy_files import read_policy
from .slots import SLOTS, plus_observation, state_potential

VARIANTS = ("mapexrl_plus", "no_pred_plus")
#: the exported file's format: not MapExRL+'s ``mapexrl_plus/1``, whose loader would drop the rule
#: bonus; :meth:`RolloutPolicyPlanner.load` reads it
FORMAT = "mapexrl_plus_rollout/1"
#: the observation keys a collected decision stores per variant (suffix _p: MapExRL+, _n: No-Pred+)
SUFFIX = {"mapexrl_plus": "_p", "no_pred_plus": "_n"}
#: the simulator's attributes that make up the state of an episode (:func:`snapshot`)
SIM_STATE = ("observed", "pose", "remaining_budget", "steps", "decisions", "distance_m",
             "failed_goals", "log", "done", "end_reason", "final_iou", "start")


@dataclass(frozen=True)
class RolloutConfig:
    """Collection, fit and selection of MapExRL+ (rollout)."""

    # --- collection
    episodes: int = 48
    """Episodes collected in all (over every worker)."""
    epsilon: float = 0.25
    """Probability that the collecting episode takes a uniform frontier on offer, not the rule's
    (the states then also come from off the rule's path)."""
    start_seed: int = 555_000
    """Episode e starts from ``draw_eval_starts(map, 1, start_seed + e)``."""
    predictor: str = "ensemble"
    rollout_members: int | None = 1
    """Ensemble members that predict inside the rollouts (None: all). The prediction costs 70 %
    of a rollout and only sets the IoU there; the decisions' observations always use the whole
    ensemble."""
    maps: str = "train"
    generated_maps: int = 24
    """The generated training plans of :mod:`mapexrl.rl.plus` (seeds 60 000-60 023) come first,
    then the KTH training maps: episode e runs on map ``e % len(maps)``."""
    generated_size_m: tuple[float, float] | None = None
    """(height, width) of the generated training and validation plans; None: from the seed."""
    # --- fit
    advantage_scale: float = 100.0
    """Advantages are fitted in units of this many reward points."""
    huber: float = 1.0
    epochs: tuple[int, ...] = (20, 60, 150)
    """Candidate training lengths (epochs over the states), chosen by the one-step gain on
    held-out episodes."""
    holdout_fraction: float = 0.25
    """Episodes held out to choose the training length."""
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    batch_states: int = 32
    cnn_channels: tuple[int, int, int] = (16, 32, 32)
    map_features: int = 64
    hidden: tuple[int, ...] = (128, 128)
    # --- selection on the validation plans (never a test map)
    rule_bonuses: tuple[float, ...] = (0.0, 0.2)
    """Candidate margins, in ``advantage_scale`` units, the fitted advantage must exceed."""
    validation_maps: int = 6
    validation_starts: int = 6
    seed: int = 0
    threads: int = 1


PROFILES = {
    "full": RolloutConfig(),
    "smoke": RolloutConfig(episodes=2, maps="none", generated_maps=2, predictor="observed",
                           generated_size_m=(13.0, 40.0),
                           epochs=(1, 2), rule_bonuses=(0.0, 0.2), validation_maps=1,
                           validation_starts=1, map_features=8, hidden=(16,),
                           cnn_channels=(4, 4, 4)),
}


# --- the simulator's state ---------------------------------------------------------------------
def snapshot(sim: Simulator) -> dict:
    """A copy of the episode state of ``sim`` (:data:`SIM_STATE`)."""
    return {k: copy.deepcopy(getattr(sim, k)) for k in SIM_STATE}


def restore(sim: Simulator, state: dict) -> None:
    """Put ``sim`` back into a :func:`snapshot` (which stays reusable)."""
    for k, v in state.items():
        setattr(sim, k, copy.deepcopy(v))


def rule_return(sim: Simulator) -> float:
    """Follow the best-utility rule from the simulator's current state to the episode's end; the
    paper's reward."""
    d = sim.decide()
    while d is not None:
        sim.drive(d, best_utility_frontier(d))
        d = sim.decide()
    return sim.reward


def rollout_returns(sim: Simulator, decision, frontiers, predictor=None) -> dict[int, float]:
    """``{k: G}``: the paper's reward of driving to frontier ``k`` of ``decision`` and then
    following the rule, predicting with ``predictor`` (default: the simulator's) inside the
    rollouts; ``sim`` is left in the state of ``decision`` with its own predictor."""
    state = snapshot(sim)
    own = sim.predictor
    out = {}
    try:
        sim.predictor = own if predictor is None else predictor
        for k in frontiers:
            restore(sim, state)
            sim.drive(decision, int(k))
            out[int(k)] = rule_return(sim)
    finally:
        sim.predictor = own
        restore(sim, state)
    return out


def rollout_predictor(predictor, members: int | None):
    """The predictor of the rollouts: the first ``members`` members of an ensemble (a shallow
    copy; the rule reads only the observed map, so the prediction serves only the IoU, its stop
    at 0.95 and the final reward), or ``predictor`` itself (None, or not an ensemble)."""
    if members is None or not hasattr(predictor, "members") or members >= len(predictor.members):
        return predictor
    light = copy.copy(predictor)
    light.members = predictor.members[:members]
    return light


# --- collection ----------------------------------------------------------------------------------
def collection_maps(cfg: RolloutConfig, data_dir=None) -> list[Map]:
    """The generated training plans first, then the KTH training maps (never a test map)."""
    maps = training_maps(PlusConfig(maps=cfg.maps, generated_maps=cfg.generated_maps,
                                    generated_size_m=cfg.generated_size_m), data_dir)
    n_kth = len(maps) - cfg.generated_maps
    maps = maps[n_kth:] + maps[:n_kth]
    check_not_test(maps)
    return maps


def collect_episode(sim: Simulator, start, episode: int, cfg: RolloutConfig) -> dict:
    """One epsilon-rule episode with the rollout returns of every frontier on offer at each
    decision: arrays of the two variants' observations (suffixes of :data:`SUFFIX`), ``G`` per
    slot (NaN in padding), the rule's slot, the slot taken (-1: not among that variant's)."""
    rng = np.random.default_rng([4242 + cfg.seed, episode])
    light = rollout_predictor(sim.predictor, cfg.rollout_members)
    rec: dict[str, list] = {}

    def add(key, value):
        rec.setdefault(key, []).append(value)

    sim.reset(start)
    d = sim.decide()
    while d is not None:
        views = {v: plus_observation(d, sim.cfg, v == "mapexrl_plus", SLOTS[v]) for v in VARIANTS}
        ks = sorted({int(k) for _, s in views.values() for k in s.index if k >= 0})
        G = rollout_returns(sim, d, ks, light)
        choice = int(rng.choice(ks)) if rng.random() < cfg.epsilon else best_utility_frontier(d)
        for v, (obs, slots) in views.items():
            x = SUFFIX[v]
            for key in ("map", "slots", "valid"):
                add(key + x, obs[key])
            add("G" + x, [G[int(k)] if k >= 0 else np.nan for k in slots.index])
            add("rule" + x, rule_slot(slots, d))
            hit = np.flatnonzero(slots.index == choice)
            add("taken" + x, int(hit[0]) if len(hit) else -1)
        add("budget", views["mapexrl_plus"][0]["budget"])
        add("phi", state_potential(sim, d))
        sim.drive(d, choice)
        d = sim.decide()
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["final_reward"] = np.float64(sim.reward)
    return out


def episode_path(out_dir: Path, episode: int) -> Path:
    return out_dir / f"episode_{episode:04d}.npz"


def collect(out_dir: str | Path, cfg: RolloutConfig = RolloutConfig(), worker: int = 0,
            workers: int = 1, data_dir=None, progress: bool = True) -> list[Path]:
    """Collect the episodes ``worker, worker + workers, ...`` below ``cfg.episodes`` into
    ``out_dir`` (one file per episode, written atomically; existing ones are skipped, so a
    stopped run resumes where it stopped). Returns the files of this worker."""
    if not 0 <= worker < workers:
        raise ValueError(f"worker {worker} is not in 0..{workers - 1}")
    torch.set_num_threads(cfg.threads)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    maps = collection_maps(cfg, data_dir)
    factory = predictor_factory(cfg.predictor)
    mine = list(range(worker, cfg.episodes, workers))
    paths = []
    for e in tqdm(mine, desc=f"rollout episodes (worker {worker})", disable=not progress):
        path = episode_path(out_dir, e)
        paths.append(path)
        if path.exists():
            continue
        m = maps[e % len(maps)]
        sim = Simulator(m, factory(m), Config())
        start = draw_eval_starts([m], 1, cfg.start_seed + e)[m.map_id][0]
        t0, c0 = time.perf_counter(), time.process_time()
        rec = collect_episode(sim, start, e, cfg)
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez_compressed(tmp, **rec, map_id=m.map_id, start=np.asarray(start),
                            wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
        os.replace(tmp, path)
    return paths


# --- the data set --------------------------------------------------------------------------------
def load_dataset(data_dirs, variant: str) -> dict[str, np.ndarray]:
    """Every collected decision of ``data_dirs`` for ``variant``: the observation arrays
    (``map``, ``slots``, ``valid``, ``budget``), ``adv`` (G - G of the rule's slot; 0 in padding),
    ``rule`` and ``episode`` (a running number per file), plus ``wall_s`` / ``cpu_s`` summed."""
    if variant not in SUFFIX:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    x = SUFFIX[variant]
    files = sorted(p for d in ([data_dirs] if isinstance(data_dirs, (str, Path)) else data_dirs)
                   for p in Path(d).glob("episode_*.npz"))
    if not files:
        raise FileNotFoundError(f"no collected episodes (episode_*.npz) in {data_dirs}: run "
                                "python -m mapexrl.rl.plus_rollout collect first")
    parts: dict[str, list] = {}
    wall = cpu = 0.0
    for i, f in enumerate(files):
        with np.load(f) as z:
            if ("G" + x) not in z:
                raise ValueError(f"{f}: not a rollout episode (no G{x})")
            G = z["G" + x]
            rule = z["rule" + x]
            adv = G - G[np.arange(len(G)), rule][:, None]
            for key, val in (("map", z["map" + x]), ("slots", z["slots" + x]),
                             ("valid", z["valid" + x]), ("budget", z["budget"]),
                             ("adv", np.nan_to_num(adv, nan=0.0)), ("rule", rule),
                             ("episode", np.full(len(G), i))):
                parts.setdefault(key, []).append(val)
            wall += float(z["wall_s"])
            cpu += float(z["cpu_s"])
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["files"] = np.asarray([str(f) for f in files])
    out["wall_s"], out["cpu_s"] = np.float64(wall), np.float64(cpu)
    return out


def _take(data: dict, idx: np.ndarray) -> dict[str, torch.Tensor]:
    b = as_tensors({k: data[k][idx] for k in ("map", "slots", "valid", "budget")})
    b["adv"] = torch.as_tensor(data["adv"][idx], dtype=torch.float32)
    b["rule"] = torch.as_tensor(data["rule"][idx], dtype=torch.int64)
    return b


def advantage_loss(q: torch.Tensor, batch: dict, cfg: RolloutConfig) -> torch.Tensor:
    """Huber loss of ``q_k - q_rule`` against ``A_k / advantage_scale`` over the valid slots."""
    pred = q - q.gather(1, batch["rule"].view(-1, 1))
    target = batch["adv"] / cfg.advantage_scale
    ok = batch["valid"] > 0.5
    return F.huber_loss(pred[ok], target[ok], delta=cfg.huber)


def choose(q: torch.Tensor, valid: torch.Tensor, rule: torch.Tensor, bonus: float) -> torch.Tensor:
    """int64 [B]: the policy's slot, ``argmax q + bonus * [rule's slot]`` over the valid slots."""
    q = q + bonus * F.one_hot(rule, q.shape[1]).to(q.dtype)
    return masked(q, valid).argmax(dim=-1)


def fit(data: dict, cfg: RolloutConfig, epochs: int, progress: bool = False) -> SlotQNet:
    """Train a :class:`SlotQNet` on every state of ``data`` for ``epochs`` epochs (seeded)."""
    torch.manual_seed(cfg.seed)
    net = SlotQNet(channels=cfg.cnn_channels, map_features=cfg.map_features, hidden=cfg.hidden)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    n = len(data["rule"])
    gen = np.random.default_rng([cfg.seed, 7])
    for _ in tqdm(range(epochs), desc="fit", disable=not progress, leave=False):
        order = gen.permutation(n)
        for i in range(0, n, cfg.batch_states):
            b = _take(data, order[i:i + cfg.batch_states])
            loss = advantage_loss(net(b), b, cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
    net.eval()
    return net


def offline_gain(net: SlotQNet, data: dict, bonus: float) -> dict:
    """On the states of ``data``: mean realised advantage of the policy's slot (the one-step
    gain over the rule), of the best slot (the oracle), and how often the policy leaves the rule."""
    with torch.no_grad():
        b = _take(data, np.arange(len(data["rule"])))
        slot = choose(net(b), b["valid"], b["rule"], bonus).numpy()
    adv = data["adv"][np.arange(len(slot)), slot]
    best = np.where(data["valid"] > 0.5, data["adv"], -np.inf).max(axis=1)
    return {"gain": float(adv.mean()), "oracle": float(best.mean()),
            "leaves_rule": float((slot != data["rule"]).mean()), "states": int(len(slot))}


# --- the policy ----------------------------------------------------------------------------------
class RolloutPolicyPlanner(Planner):
    """A fitted :class:`SlotQNet` and its rule bonus behind the planner interface; from an
    exported file: :meth:`load`."""

    def __init__(self, net: SlotQNet, variant: str, bonus: float, cfg: Config = Config()):
        self.net, self.variant, self.bonus, self.cfg = net, variant, bonus, cfg
        self.name = f"{variant}_rollout"

    @classmethod
    def load(cls, path: str | Path, cfg: Config = Config()) -> "RolloutPolicyPlanner":
        """The planner of an :func:`export`-ed file; clear errors for a missing or foreign one."""
        def build(saved: dict) -> SlotQNet:
            net = SlotQNet(**saved["net"])
            net.load_state_dict(saved["weights"]["q"])
            saved["rule_bonus"] = float(saved["rule_bonus"])  # a file without it is not one
            if saved.get("variant") not in SLOTS:
                raise KeyError("variant")
            return net

        net, saved = read_policy(path, FORMAT, "rollout policy",
                                 f"no rollout policy at {path}: fit one with python -m "
                                 f"mapexrl.rl.plus_rollout fit <variant> --out {Path(path).parent}",
                                 build)
        return cls(net, saved["variant"], saved["rule_bonus"], cfg)

    def choose(self, decision) -> int:
        obs, slots = plus_observation(decision, self.cfg, self.variant == "mapexrl_plus",
                                      SLOTS[self.variant])
        b = as_tensors({k: np.asarray(v)[None] for k, v in obs.items()})
        with torch.no_grad():
            s = choose(self.net(b), b["valid"], torch.tensor([rule_slot(slots, decision)]),
                       self.bonus)
        return int(slots.index[int(s[0])])


def validate(planners: dict[str, Planner], cfg: RolloutConfig, progress: bool = True) -> dict:
    """Every planner on the validation plans' starts: ``{name: [reward per start]}``."""
    maps, starts = validation_maps(PlusConfig(validation_maps=cfg.validation_maps,
                                              validation_starts=cfg.validation_starts,
                                              validation_size_m=cfg.generated_size_m))
    return paired_rewards(planners, maps, starts, cfg.predictor, progress)


def paired_rewards(planners: dict[str, Planner], maps, starts: dict, predictor: str,
                   progress: bool = True) -> dict:
    """Every planner from every start of ``starts`` (map id -> cells) on ``maps``, one simulator
    per start: ``{name: [reward per start]}``, paired across the planners."""
    factory = predictor_factory(predictor)
    out: dict[str, list] = {name: [] for name in planners}
    jobs = [(m, tuple(c)) for m in maps for c in starts[m.map_id]]
    for m, cell in tqdm(jobs, desc="validation", disable=not progress, leave=False):
        sim = Simulator(m, factory(m), Config())
        for name, planner in planners.items():
            out[name].append(float(run_episode(sim, planner, cell)["reward"]))
    return out


def export(net: SlotQNet, variant: str, bonus: float, cfg: RolloutConfig, path: Path,
           info: dict) -> Path:
    """The policy file (:data:`FORMAT`: the SlotQNet, its sizes, the slot configuration and the
    rule bonus) that :meth:`RolloutPolicyPlanner.load` reads."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": FORMAT, "variant": variant, "algorithm": "rollout",
                "net": dict(channels=tuple(cfg.cnn_channels), map_features=cfg.map_features,
                            hidden=tuple(cfg.hidden)),
                "slots": asdict(SLOTS[variant]), "rule_bonus": float(bonus),
                "weights": {"q": net.state_dict()}, "info": info}, tmp)
    os.replace(tmp, path)
    return path


def split_episodes(data: dict, fraction: float, seed: int) -> tuple[dict, dict]:
    """(fit part, held-out part) of ``data`` by whole episodes (a seeded draw of ``fraction``
    of the episode files held out)."""
    n = len(data["files"])
    held = np.random.default_rng([seed, 11]).permutation(n)[:max(1, round(fraction * n))]
    mask = np.isin(data["episode"], held)
    per_state = [k for k, v in data.items() if isinstance(v, np.ndarray) and v.ndim >= 1
                 and len(v) == len(mask) and k != "files"]
    return ({k: data[k][~mask] for k in per_state}, {k: data[k][mask] for k in per_state})


def fit_and_select(variant: str, data_dirs, out_dir: str | Path, cfg: RolloutConfig = RolloutConfig(),
                   progress: bool = True) -> Path:
    """Choose the training length by the one-step gain on held-out episodes (a fit on the
    others), fit on every collected state, validate that network with every candidate bonus
    beside the rule on the validation plans, and export the best bonus (ties: the larger, i.e.
    the policy closer to the rule) to ``out_dir/policy.pt`` with ``run.json`` and
    ``validation.json``."""
    out_dir = Path(out_dir)
    if out_dir.resolve() == (POLICY_ROOT / variant).resolve():
        raise ValueError(f"{out_dir} holds the {variant} policy of Table II (format mapexrl_plus/1), "
                         "which a rollout policy must not replace: choose another --out")
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    data = load_dataset(data_dirs, variant)
    part, held = split_episodes(data, cfg.holdout_fraction, cfg.seed)
    held_rows = []
    for e in cfg.epochs:
        net = fit(part, cfg, e, progress)
        for bonus in cfg.rule_bonuses:
            held_rows.append({"epochs": e, "bonus": bonus, **offline_gain(net, held, bonus)})
    epochs = max(held_rows, key=lambda r: r["gain"])["epochs"]
    net = fit(data, cfg, epochs, progress)
    planners: dict[str, Planner] = {"rule": UtilityGreedy()}
    for bonus in cfg.rule_bonuses:
        planners[f"bonus={bonus}"] = RolloutPolicyPlanner(net, variant, bonus)
    rewards = validate(planners, cfg, progress)
    rule = np.asarray(rewards["rule"])
    rows = []
    for bonus in cfg.rule_bonuses:
        r = np.asarray(rewards[f"bonus={bonus}"])
        mean, half, n = mean_ci(r - rule)
        rows.append({"bonus": bonus, "mean_reward": float(r.mean()), "minus_rule": mean,
                     "minus_rule_ci95": half, "episodes": n,
                     "training_states": offline_gain(net, data, bonus)})
    best = max(rows, key=lambda r: (round(r["minus_rule"], 6), r["bonus"]))
    info = {"variant": variant, "config": asdict(cfg), "data": [str(d) for d in (
        [data_dirs] if isinstance(data_dirs, (str, Path)) else data_dirs)],
        "states": int(len(data["rule"])), "episodes": int(len(data["files"])),
        "files": [Path(f).name for f in data["files"]],
        "collect_wall_s": float(data["wall_s"]), "collect_cpu_s": float(data["cpu_s"]),
        "held_out": held_rows, "epochs": int(epochs), "chosen": best,
        "rule_mean_reward": float(rule.mean()), "fit_and_validate_s": time.perf_counter() - t0,
        "code_version": code_version(), "torch": torch.__version__}
    path = export(net, variant, best["bonus"], cfg, out_dir / "policy.pt",
                  {k: info[k] for k in ("states", "episodes", "epochs", "chosen", "code_version")})
    (out_dir / "run.json").write_text(json.dumps(info, indent=1))
    (out_dir / "validation.json").write_text(json.dumps(
        {"candidates": rows, "episodes": rewards}, indent=1))
    return path


def summary(run_dirs, out: str | Path) -> Path:
    """A markdown table of fitted runs (their ``run.json`` and ``validation.json``)."""
    lines = ["| variant | episodes | states | epochs | bonus | held-out one-step gain | oracle | "
             "validation reward | rule | minus rule (95 % CI) | leaves the rule (training states) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for d in map(Path, run_dirs):
        run = json.loads((d / "run.json").read_text())
        val = json.loads((d / "validation.json").read_text())
        for c in val["candidates"]:
            held = [r for r in run["held_out"] if r["epochs"] == run["epochs"] and r["bonus"] == c["bonus"]]
            chosen = " (chosen)" if c["bonus"] == run["chosen"]["bonus"] else ""
            lines.append(
                f"| {run['variant']}{chosen} | {run['episodes']} | {run['states']} | {run['epochs']} | "
                f"{c['bonus']} | {held[0]['gain']:.1f} | {held[0]['oracle']:.1f} | "
                f"{c['mean_reward']:.1f} | {run['rule_mean_reward']:.1f} | "
                f"{c['minus_rule']:+.1f} ± {c['minus_rule_ci95']:.1f} | "
                f"{c['training_states']['leaves_rule']:.2f} |")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mapexrl.rl.plus_rollout",
                                description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="rollout returns on the training maps (resumable)")
    c.add_argument("--out", required=True)
    c.add_argument("--episodes", type=int)
    c.add_argument("--worker", type=int, default=0)
    c.add_argument("--workers", type=int, default=1)
    f = sub.add_parser("fit", help="fit, validate and export a policy")
    f.add_argument("variant", choices=VARIANTS)
    f.add_argument("--data", required=True, nargs="+", help="folders of collected episodes")
    f.add_argument("--out", required=True)
    f.add_argument("--epochs", type=int, nargs="+", help="candidate training lengths")
    f.add_argument("--bonuses", type=float, nargs="+",
                   help="candidate rule bonuses (margins), in advantage_scale units")
    f.add_argument("--validation-starts", type=int, help="starts per validation plan")
    m = sub.add_parser("summary", help="a markdown table of fitted runs")
    m.add_argument("runs", nargs="+", help="folders written by fit")
    m.add_argument("--out", required=True)
    for q in (c, f):
        q.add_argument("--profile", choices=sorted(PROFILES), default="full")
        q.add_argument("--threads", type=int)
        q.add_argument("--data-dir", help="folder of KTH maps")
    args = p.parse_args(argv)
    if args.command == "summary":
        try:
            print(f"wrote {summary(args.runs, args.out)}")
        except (FileNotFoundError, KeyError, json.JSONDecodeError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        return 0
    cfg = PROFILES[args.profile]
    over = {"threads": args.threads, "episodes": getattr(args, "episodes", None),
            "validation_starts": getattr(args, "validation_starts", None)}
    for key, name in (("epochs", "epochs"), ("rule_bonuses", "bonuses")):
        if getattr(args, name, None):
            over[key] = tuple(getattr(args, name))
    cfg = replace(cfg, **{k: v for k, v in over.items() if v is not None})
    try:
        if args.command == "collect":
            paths = collect(args.out, cfg, args.worker, args.workers, args.data_dir)
            print(f"{len(paths)} episodes in {args.out}")
        else:
            print(f"wrote {fit_and_select(args.variant, args.data, args.out, cfg)}")
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
