"""Training of MapExRL+ and No-Pred+ (issue 15; docs/deviations.md, "MapExRL+").

Read top to bottom: the configuration, the maps, the episode loop, validation, checkpoints, and
:func:`train_plus`, the resumable entry point. The replay buffer is :mod:`.replay`, the learners
(SAC on slot-structured networks, or the fallback masked double DQN) :mod:`.plus_learners`::

    python -m mapexrl.rl.plus mapexrl_plus --out weights/policies/mapexrl_plus
    python -m mapexrl.rl.plus no_pred_plus --out weights/policies/no_pred_plus

A run has three phases, all in one loop over decisions:

1. **seed**: ``seed_decisions`` decisions of the best-utility rule, epsilon-greedy over the
   slots, into the replay buffer (each transition remembers the rule's slot);
2. **pretrain**: ``pretrain_steps`` gradient steps on those transitions: behaviour cloning of
   the rule for the actor (cross-entropy of the rule's slot) and Monte-Carlo returns for the
   critic (DQN: Monte-Carlo returns plus DQfD's large-margin loss);
3. **fine-tune**: SAC (or DQN) until ``total_decisions``, ``gradient_steps`` per decision.

Every ``validate_every`` decisions the deterministic policy runs on the validation maps
(generated plans whose seeds no training or evaluation set uses, never a test map); the
validation log records its reward, the rule's on the same starts, and the critic diagnostics
(:func:`validate`). The best checkpoint by validation reward is the exported policy.

**Determinism and resumption.** Every random draw comes from a generator seeded by the run's
seed and a counter (episode number, gradient step), and checkpoints are written between
episodes, so a run killed at any moment (``kill -9``) and rerun continues bit for bit where its
last checkpoint left off, and ends with the same weights as an uninterrupted run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr
from ..progress import tqdm

from ..artifacts import POLICY_FILE, POLICY_ROOT, code_version
from ..config import Config
from ..envs.common import StartSampler, resolve_maps
from ..generator import generate_floor_plan
from ..maps import Map, building_of, map_from_raw, split_ids
from ..prediction.sets import PREDICTOR_GENERATED_SEEDS
from ..registry import make_predictor, predictor_factory
from ..simulator import Simulator
from ..sources import GENERATED_SEEDS, generated_map
from ..starts import draw_eval_starts
from ..tables import mean_ci
from .plus_learners import LEARNERS, DQNLearner, SACLearner, net_kwargs  # noqa: F401 (re-exported)
from .plus_lookahead import FEATURES as LOOKAHEAD_SLOT_FEATURES
from .plus_lookahead import FORMAT as LOOKAHEAD_FORMAT
from .plus_lookahead import HORIZON, TEACHERS, LookaheadFeatures, lookahead_observation, teacher_choice
from .plus_nets import as_batch
from .replay import ReplayBuffer
from ..planners import best_utility_frontier
from .slots import SLOT_FEATURES, SLOTS, empty_observation, \
    plus_observation, state_potential  # noqa: F401 (empty_observation re-exported)

VARIANTS = ("mapexrl_plus", "no_pred_plus")
#: generated plans added to the training maps (MapExRL+'s own seeds)
TRAIN_GENERATED_SEEDS = range(60_000, 60_100)
#: generated plans of the validation: never trained on, never a test or evaluation map
VALIDATION_SEEDS = range(80_000, 80_006)
VALIDATION_STARTS_SEED = 80_001
#: the 8 generated plans of the issue's evaluation "on plans never used in training"
GENERATED_EVAL_SEEDS = range(70_000, 70_008)


@dataclass(frozen=True)
class PlusConfig:
    """A MapExRL+ / No-Pred+ run. Decisions are environment steps of the frontier task."""

    algorithm: str = "sac"
    """``"sac"`` (MapExRL+) or ``"dqn"`` (masked double DQN on the same slot head: the fallback)."""
    total_decisions: int = 8_000
    """Decisions in all (seed phase included; the paper trains 10 000, which with validation
    does not fit the 3 h bar on 2 cores)."""
    seed_decisions: int = 1_500
    """Decisions of the epsilon-greedy best-utility rule that seed the replay buffer."""
    seed_epsilon: float = 0.3
    """Probability of a uniform valid slot instead of the rule's during seeding."""
    pretrain_steps: int = 2_000
    """Gradient steps of behaviour cloning + Monte-Carlo returns after seeding."""
    gradient_steps: int = 1
    """Gradient steps per fine-tuning decision."""
    batch_size: int = 128
    buffer_size: int = 12_000
    """Transitions kept (the oldest episodes are dropped beyond)."""
    gamma: float = 1.0
    """Per decision; 1 keeps the shaped return equal to the paper's return minus Phi(s_0)."""
    reward_scale: float = 0.01
    """The shaped reward is reward_scale x (Phi(s') - Phi(s)): order 1 per decision."""
    learning_rate: float = 3e-4
    tau: float = 0.005
    """Polyak factor of the target networks."""
    # --- SAC
    soft_temperature: float = 0.1
    """Temperature of the actor's soft-argmax relaxation of the chosen slot's Q."""
    init_alpha: float = 0.02
    target_entropy_per_slot: float = -1.0
    """Target entropy per valid slot's action dimension (SB3's -dim(A), per valid slot)."""
    bc_std: float = 0.3
    """Action std the behaviour cloning pulls the actor towards (exploration at fine-tuning)."""
    bc_weight_finetune: float = 0.0
    """Weight of the behaviour-cloning loss on the seeded transitions while fine-tuning (a
    TD3+BC-style anchor to the rule; 0: plain SAC)."""
    # --- DQN
    epsilon_start: float = 0.1
    epsilon_end: float = 0.02
    epsilon_decay_decisions: int = 4_000
    margin: float = 0.5
    """DQfD's large margin (in reward units) between the rule's slot and the others."""
    margin_weight: float = 1.0
    margin_weight_finetune: float = 0.1
    """Weight of the margin loss on the seeded transitions while fine-tuning."""
    # --- networks
    cnn_channels: tuple[int, int, int] = (16, 32, 32)
    map_features: int = 64
    hidden: tuple[int, ...] = (128, 128)
    bf16: bool = False
    """bf16 autocast around the gradient step's forward passes (see docs/deviations.md)."""
    # --- maps, validation, checkpoints
    maps: str = "train"
    generated_maps: int = 24
    """Generated plans (:data:`TRAIN_GENERATED_SEEDS`) added to ``maps``."""
    generated_size_m: tuple[float, float] | None = None
    """(height, width) of the generated training plans; None draws them from the seed."""
    predictor: str = "ensemble"
    """A predictor name of the registry, or :data:`HELD_OUT_KTH`."""
    lookahead: bool = False
    """Append the lookahead features to each slot (:mod:`.plus_lookahead`): MapExRL+
    (lookahead) / No-Pred+ (lookahead)."""
    teacher: str = "utility"
    """Who seeds the buffer and is behaviour-cloned (:data:`~.plus_lookahead.TEACHERS`;
    ``"lookahead_optimistic"`` needs ``lookahead``)."""
    validate_every: int = 1_000
    validation_maps: int = 6
    """The first this many plans of :data:`VALIDATION_SEEDS`."""
    validation_starts: int = 2
    validation_size_m: tuple[float, float] | None = None
    checkpoint_minutes: float = 5.0
    """A checkpoint at the first episode end this long after the last one (and after each
    validation); 0: after every episode."""
    max_hours: float | None = 2.75
    """Wall-clock cap over all invocations: the run stops (checkpointed, exported) beyond it."""
    seed: int = 0
    threads: int = 2


PROFILES = {
    "full": PlusConfig(),
    "smoke": PlusConfig(total_decisions=160, seed_decisions=60, pretrain_steps=60, batch_size=32,
                        buffer_size=400, generated_maps=3, maps="none",
                        generated_size_m=(13.0, 40.0), predictor="observed", validate_every=80,
                        validation_maps=2, validation_starts=1, validation_size_m=(13.0, 40.0),
                        checkpoint_minutes=0.0, max_hours=None, hidden=(64, 64),
                        map_features=32),
}
#: MapExRL+ (lookahead): the lookahead features, the optimistic lookahead as the teacher, the KTH
#: training maps predicted by the ensembles held out from their buildings (as at test time), and
#: a fifth of the decisions, validated on 4 of the 6 plans (a lookahead decision costs 1-2.5
#: CPU-s, against 0.3 without)
PROFILES["lookahead"] = replace(PROFILES["full"], lookahead=True, teacher="lookahead_optimistic",
                                predictor="ensemble_held_out_kth", total_decisions=1_600,
                                seed_decisions=800, validate_every=800, validation_maps=4,
                                max_hours=2.5)
PROFILES["smoke_lookahead"] = replace(PROFILES["smoke"], lookahead=True,
                                      teacher="lookahead_optimistic")

#: predictor of the lookahead profile: a KTH map is predicted by the ensemble trained without its
#: building (real buildings the predictor has not seen, as the test maps), any other map by the
#: committed ensemble
HELD_OUT_KTH = "ensemble_held_out_kth"


def plus_predictor_factory(name: str):
    """``map -> predictor`` for ``name`` (a registry name or :data:`HELD_OUT_KTH`)."""
    if name != HELD_OUT_KTH:
        return predictor_factory(name)
    return lambda m: make_predictor("ensemble_held_out" if building_of(m.map_id) else "ensemble", m)


# --- maps ------------------------------------------------------------------------------------
def _plan(seed: int, size) -> Map:
    if size is None:
        return generated_map(seed)
    plan = generate_floor_plan(seed, height_m=size[0], width_m=size[1])
    return map_from_raw(plan.map_id, plan.occ_map, plan.valid_space)


def training_maps(cfg: PlusConfig, data_dir=None) -> list[Map]:
    """``cfg.maps`` (a split name; ``"none"``: no KTH map) plus ``cfg.generated_maps`` plans."""
    if cfg.generated_maps > len(TRAIN_GENERATED_SEEDS):
        raise ValueError(f"generated_maps={cfg.generated_maps}: at most {len(TRAIN_GENERATED_SEEDS)}")
    base = [] if cfg.maps == "none" else resolve_maps(cfg.maps, data_dir)
    return base + [_plan(s, cfg.generated_size_m) for s in TRAIN_GENERATED_SEEDS[:cfg.generated_maps]]


def validation_maps(cfg: PlusConfig) -> tuple[list[Map], dict]:
    """The validation plans and their fixed starts; never a test map (checked)."""
    maps = [_plan(s, cfg.validation_size_m) for s in VALIDATION_SEEDS[:cfg.validation_maps]]
    check_not_test(maps)
    return maps, draw_eval_starts(maps, cfg.validation_starts, VALIDATION_STARTS_SEED)


def check_not_test(maps: list[Map]) -> None:
    """ValueError when a map is a test map (KTH or its generated stand-in) or an evaluation plan."""
    forbidden = set(split_ids("test")) | {f"gen_{s:05d}" for s in GENERATED_SEEDS["test"]} \
        | {f"gen_{s:05d}" for s in GENERATED_EVAL_SEEDS}
    bad = [m.map_id for m in maps if m.map_id in forbidden]
    if bad:
        raise ValueError(f"validation may not use test or evaluation maps: {bad}")


assert not (set(TRAIN_GENERATED_SEEDS) | set(VALIDATION_SEEDS) | set(GENERATED_EVAL_SEEDS)) & (
    set(GENERATED_SEEDS["train"]) | set(GENERATED_SEEDS["test"]) | set(PREDICTOR_GENERATED_SEEDS))
assert not set(TRAIN_GENERATED_SEEDS) & (set(VALIDATION_SEEDS) | set(GENERATED_EVAL_SEEDS))
assert not set(VALIDATION_SEEDS) & set(GENERATED_EVAL_SEEDS)


# --- episodes --------------------------------------------------------------------------------
def _generator(*counters: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(np.random.SeedSequence(counters).generate_state(1)[0]))


def run_plus_episode(sim: Simulator, start, choose, use_prediction: bool, cfg: PlusConfig,
                     on_decision=None, features: LookaheadFeatures | None = None) -> dict:
    """One episode from ``start``; ``choose(obs, slots, decision) -> (slot, rule_slot)``.
    Returns the observations, slots taken, rule slots, shaped rewards and the summary.
    ``features``: append the lookahead features to the observation."""
    sim.reset(start)
    obs_list, actions, rules, rewards = [], [], [], []
    decision = sim.decide()
    while decision is not None:
        if features is None:
            obs, slots = plus_observation(decision, sim.cfg, use_prediction)
        else:
            obs, slots = lookahead_observation(decision, features, sim.cfg, use_prediction)
        slot, rule = choose(obs, slots, decision)
        if on_decision is not None:
            on_decision(obs, slots, decision, slot)
        phi = state_potential(sim, decision)
        sim.drive(decision, int(slots.index[slot]))
        decision = sim.decide()
        phi2 = state_potential(sim, decision)
        obs_list.append(obs)
        actions.append(slot)
        rules.append(rule)
        rewards.append(cfg.reward_scale * (phi2 - phi))
    return {"obs": obs_list, "actions": actions, "rule_slots": rules,
            "rewards": np.asarray(rewards, np.float32), "summary": sim.summary()}


def rule_slot(slots, decision) -> int:
    """The slot holding the best-utility frontier (the first slot of the utility ranking)."""
    return int(np.flatnonzero(slots.index == best_utility_frontier(decision))[0])


def teacher_slot(obs: dict, slots, decision, cfg: PlusConfig) -> int:
    """The slot of the run's teacher (``cfg.teacher``): the rule's, or the best optimistic
    lookahead score's."""
    return teacher_choice(obs, rule_slot(slots, decision), cfg.teacher)


# --- validation ------------------------------------------------------------------------------
def validate(learner, sims: dict, starts: dict, use_prediction: bool, cfg: PlusConfig,
             policy: bool = True, features: LookaheadFeatures | None = None) -> dict:
    """The deterministic policy (``policy=False``: the run's teacher, by default the best-utility
    rule; ``features``: the lookahead features, which a lookahead run needs) on every validation
    start: mean paper reward, per-episode rewards, and at every decision the critic diagnostics:

    * ``critic_actor_agreement``: fraction of decisions where the critic's best valid slot is the
      actor's choice;
    * ``rule_agreement``: fraction where the actor chooses the rule's slot;
    * ``q_utility_spearman``: Spearman correlation of per-slot Q with the utility score over the
      valid slots, averaged over decisions with at least 3 valid slots;
    * ``q_sensitivity_hard`` / ``q_sensitivity_soft``: mean |change| of the chosen slot's Q and of
      the actor's soft-argmax Q when only the non-argmax action dimensions are redrawn;
    * ``q_spread``: mean (max - min) of per-slot Q over the valid slots.
    """
    rows, agree, rule_agree, corr, hard, soft, spread = [], [], [], [], [], [], []
    gen = _generator(cfg.seed, 99)

    def diagnose(obs, slots, decision, slot):
        b = as_batch(obs)
        with torch.no_grad():
            q = learner.slot_values(b)[0].numpy()
        ok = obs["valid"] > 0.5
        agree.append(int(np.argmax(np.where(ok, q, -np.inf))) == slot)
        rule_agree.append(slot == teacher_slot(obs, slots, decision, cfg))
        util = obs["slots"][ok, SLOT_FEATURES.index("utility")]
        if ok.sum() >= 3 and np.ptp(util) > 0 and np.ptp(q[ok]) > 0:
            corr.append(spearmanr(q[ok], util).statistic)
        spread.append(float(np.ptp(q[ok])))
        h, s = learner.soft_sensitivity(b, gen)
        hard.append(h)
        soft.append(s)

    def choose(obs, slots, decision):
        if not policy:
            return teacher_slot(obs, slots, decision, cfg), -1
        return learner.act(obs, gen, explore=False), -1

    for map_id, cells in starts.items():
        for cell in cells:
            ep = run_plus_episode(sims[map_id], cell, choose, use_prediction, cfg,
                                  diagnose if policy else None, features)
            rows.append({"map": map_id, "start": [int(cell[0]), int(cell[1])],
                         "reward": float(ep["summary"]["reward"])})
    out = {"mean_reward": float(np.mean([r["reward"] for r in rows])), "episodes": rows}
    if policy:
        def m(x):
            return float(np.mean(x)) if len(x) else float("nan")
        out.update(critic_actor_agreement=m(agree), rule_agreement=m(rule_agree),
                   q_utility_spearman=m(corr), q_sensitivity_hard=m(hard),
                   q_sensitivity_soft=m(soft), q_spread=m(spread), val_decisions=len(agree))
    return out


def paired_gap(rows: list[dict], rule_rows: list[dict]) -> tuple[float, float]:
    """Mean and 95 % t half-width of the per-start reward differences policy - rule between two
    validations of the same starts (``validate``'s ``episodes``): whether a validation's lead
    over the rule is more than the spread of a few episodes."""
    rule = {(r["map"], tuple(r["start"])): r["reward"] for r in rule_rows}
    keys = [(r["map"], tuple(r["start"])) for r in rows]
    if set(keys) != set(rule):
        raise ValueError("the two validations ran different starts")
    mean, half, _ = mean_ci([r["reward"] - rule[k] for r, k in zip(rows, keys)])
    return mean, half


# --- checkpoints -----------------------------------------------------------------------------
def _atomic_torch_save(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def export_plus_policy(learner, variant: str, cfg: PlusConfig, path: Path, info: dict) -> Path:
    """What evaluation needs: the actor (SAC) or the Q-network (DQN), the network sizes and the
    slot configuration; a few hundred kB."""
    extra = {"format": LOOKAHEAD_FORMAT, "horizon": HORIZON, "teacher": cfg.teacher,
             "features": list(LOOKAHEAD_SLOT_FEATURES)} if cfg.lookahead else {}
    _atomic_torch_save({"format": "mapexrl_plus/1", "variant": variant, "algorithm": cfg.algorithm,
                        "net": net_kwargs(cfg), "slots": asdict(SLOTS[variant]),
                        "weights": learner.export(), "info": info, **extra}, path)
    return path


# --- the run ---------------------------------------------------------------------------------
@dataclass
class RunState:
    """Counters of a run (with the learner and the buffer, everything a checkpoint holds)."""

    decisions: int = 0
    episodes: int = 0
    grad_steps: int = 0
    pretrained: bool = False
    validations: list = field(default_factory=list)
    rule_validation: dict | None = None
    best_reward: float = -math.inf
    wall_s: float = 0.0
    cpu_s: float = 0.0
    invocations: int = 0


def train_plus(variant: str, out_dir: str | Path | None = None, cfg: PlusConfig = PlusConfig(),
               progress: bool = True, data_dir=None, stop_after_episodes: int | None = None) -> Path:
    """Train MapExRL+ or No-Pred+ into ``out_dir`` (default ``weights/policies/<variant>``);
    resumes from ``out_dir/checkpoint/state.pt``; returns the exported ``policy.pt`` (the best
    checkpoint by validation). ``stop_after_episodes`` ends this invocation after that many
    episodes without finishing the run (tests: an interruption)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    if cfg.algorithm not in LEARNERS:
        raise ValueError(f"algorithm must be one of {sorted(LEARNERS)}, got {cfg.algorithm!r}")
    if cfg.teacher not in TEACHERS or (cfg.teacher != "utility" and not cfg.lookahead):
        raise ValueError(f"teacher must be one of {TEACHERS} (other than 'utility' only with the "
                         f"lookahead features), got {cfg.teacher!r}")
    out = Path(out_dir or POLICY_ROOT / variant)
    final = out / POLICY_FILE
    if final.exists() and (out / "run.json").exists() and \
            json.loads((out / "run.json").read_text()).get("complete"):
        return final
    torch.set_num_threads(cfg.threads)
    use_prediction = variant == "mapexrl_plus"
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "checkpoint"
    ckpt.mkdir(exist_ok=True)
    torch.manual_seed(cfg.seed)  # the initial weights; every later draw has its own generator
    learner = LEARNERS[cfg.algorithm](cfg)
    buffer = ReplayBuffer(cfg.buffer_size, Config().scoring.top_n,
                          len(LOOKAHEAD_SLOT_FEATURES) if cfg.lookahead else None)
    features = LookaheadFeatures() if cfg.lookahead else None
    state = RunState()
    if (ckpt / "state.pt").exists():
        saved = torch.load(ckpt / "state.pt", weights_only=False)
        if _identity(saved["config"]) != _identity(asdict(cfg)):
            raise ValueError(f"{ckpt / 'state.pt'}: a checkpoint of another configuration; "
                             f"remove {out} or train into another folder")
        learner.load(saved["learner"])
        buffer.load(saved["buffer"])
        state = RunState(**saved["state"])
    state.invocations += 1
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    wall0, cpu0 = state.wall_s, state.cpu_s

    def clock() -> None:
        state.wall_s = wall0 + time.perf_counter() - t_wall
        state.cpu_s = cpu0 + time.process_time() - t_cpu

    def save(best: bool = False) -> None:
        clock()
        _atomic_torch_save({"config": asdict(cfg), "learner": learner.state(),
                            "buffer": buffer.state(), "state": asdict(state)}, ckpt / "state.pt")
        if best:
            export_plus_policy(learner, variant, cfg, ckpt / "best_policy.pt",
                               {"decisions": state.decisions})

    run_info = {"variant": variant, "config": asdict(cfg), "code_version": code_version(),
                "torch": torch.__version__}
    info_path = out / "run.json"
    if info_path.exists():
        run_info = {**json.loads(info_path.read_text()), "code_version_resumed": code_version()}
    info_path.write_text(json.dumps(run_info, indent=1))
    log_path = out / "train_log.jsonl"
    _keep_log_until(log_path, state.episodes)
    predictor = plus_predictor_factory(cfg.predictor)
    maps = training_maps(cfg, data_dir)
    val_maps, val_starts = validation_maps(cfg)
    sims: dict[str, Simulator] = {}

    def sim_for(m: Map) -> Simulator:
        if m.map_id not in sims:
            sims[m.map_id] = Simulator(m, predictor(m))
        return sims[m.map_id]

    val_sims = {m.map_id: sim_for(m) for m in val_maps}
    sampler = StartSampler(Config())
    if state.rule_validation is None:
        state.rule_validation = validate(learner, val_sims, val_starts, use_prediction, cfg,
                                         policy=False, features=features)
    bar = tqdm(total=cfg.total_decisions, initial=state.decisions, desc=variant, unit="decision",
               disable=not progress)
    last_save = time.perf_counter()
    episodes_now = 0
    capped = False
    while state.decisions < cfg.total_decisions:
        if cfg.max_hours is not None and wall0 + time.perf_counter() - t_wall > cfg.max_hours * 3600:
            capped = True
            break
        if state.decisions >= cfg.seed_decisions and not state.pretrained:
            stats = {}
            for _ in tqdm(range(cfg.pretrain_steps), desc="pretrain", disable=not progress,
                          leave=False):
                stats = learner.pretrain_step(_sample(buffer, cfg, state))
                state.grad_steps += 1
            state.pretrained = True
            _log(log_path, {"event": "pretrained", "decisions": state.decisions, **stats},
                 state.episodes + 1)
        seeding = not state.pretrained
        rng = np.random.default_rng([cfg.seed, state.episodes])
        gen = _generator(cfg.seed, 1, state.episodes)
        m = maps[int(rng.integers(len(maps)))]
        start = sampler.draw(m, rng)
        losses = []

        def choose(obs, slots, decision):
            rule = teacher_slot(obs, slots, decision, cfg)
            if seeding:
                if rng.random() < cfg.seed_epsilon:
                    return int(rng.choice(np.flatnonzero(slots.valid))), rule
                return rule, rule
            if isinstance(learner, DQNLearner):
                learner.decisions = state.decisions
            slot = learner.act(obs, gen, explore=True)
            for _ in range(cfg.gradient_steps):
                if buffer.size >= cfg.batch_size:
                    losses.append(learner.update(_sample(buffer, cfg, state), gen))
                    state.grad_steps += 1
            state.decisions += 1
            bar.update(1)
            return slot, rule

        ep = run_plus_episode(sim_for(m), start, choose, use_prediction, cfg, features=features)
        if not ep["actions"]:  # a start from which the episode ends before its first decision
            state.episodes += 1
            continue
        if seeding:
            state.decisions += len(ep["actions"])
            bar.update(len(ep["actions"]))
        buffer.add_episode(ep["obs"], ep["actions"], ep["rule_slots"], ep["rewards"], cfg.gamma,
                           seeding)
        state.episodes += 1
        episodes_now += 1
        s = ep["summary"]
        row = {"event": "episode", "episode": state.episodes, "decisions": state.decisions,
               "map": s["map"], "reward": s["reward"], "shaped_return": float(ep["rewards"].sum()),
               "phase": "seed" if seeding else "finetune"}
        if losses:
            row.update({k: float(np.mean([x[k] for x in losses])) for k in losses[0]})
        _log(log_path, row, state.episodes)
        validated = False
        if state.pretrained and state.decisions // cfg.validate_every > len(state.validations):
            v = validate(learner, val_sims, val_starts, use_prediction, cfg, features=features)
            v["decisions"] = state.decisions
            v["minus_rule"] = v["mean_reward"] - state.rule_validation["mean_reward"]
            v["minus_rule_ci95"] = paired_gap(v["episodes"], state.rule_validation["episodes"])[1]
            state.validations.append({k: x for k, x in v.items() if k != "episodes"})
            _log(log_path, {"event": "validation", **v}, state.episodes)
            best = v["mean_reward"] > state.best_reward
            if best:
                state.best_reward = v["mean_reward"]
            validated = True
        if validated or time.perf_counter() - last_save >= cfg.checkpoint_minutes * 60:
            save(best=validated and best)
            last_save = time.perf_counter()
        if stop_after_episodes is not None and episodes_now >= stop_after_episodes:
            bar.close()
            return ckpt / "state.pt"
    bar.close()
    save()
    best_file = ckpt / "best_policy.pt"
    info = {"decisions": state.decisions, "episodes": state.episodes,
            "grad_steps": state.grad_steps, "train_time_s": round(state.wall_s, 1),
            "cpu_time_s": round(state.cpu_s, 1), "invocations": state.invocations,
            "capped": capped, "best_validation_reward": state.best_reward,
            "rule_validation_reward": state.rule_validation["mean_reward"],
            "validations": state.validations}
    if best_file.exists():
        saved = torch.load(best_file, weights_only=False)
        saved["info"] = {**saved["info"], "run_decisions": info["decisions"],
                         "train_time_s": info["train_time_s"]}
        _atomic_torch_save(saved, final)
        info["exported"] = f"best by validation (decision {saved['info']['decisions']})"
    else:
        export_plus_policy(learner, variant, cfg, final, {"decisions": state.decisions})
        info["exported"] = "last (no validation ran)"
    # a capped run is not complete: rerun with a larger max_hours, it goes on
    run_info = {**json.loads(info_path.read_text()), **info, "complete": not capped}
    info_path.write_text(json.dumps(run_info, indent=1))
    return final


#: settings a resumed run may change (they do not change what it computes)
RESUMABLE_CHANGES = ("max_hours", "threads", "checkpoint_minutes")


def _identity(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k not in RESUMABLE_CHANGES}


def _sample(buffer: ReplayBuffer, cfg: PlusConfig, state: RunState) -> dict:
    rng = np.random.default_rng([cfg.seed, 2, state.grad_steps])
    return buffer.batch(rng.integers(0, buffer.size, size=min(cfg.batch_size, buffer.size)))


def _log(path: Path, row: dict, at_episode: int) -> None:
    """Append a row to the run's log; ``at_episode``: the episodes a checkpoint must hold for
    the row to stand (rows past the last checkpoint of a killed invocation are redone)."""
    with open(path, "a") as f:
        f.write(json.dumps({**row, "at_episode": at_episode}) + "\n")


def _keep_log_until(path: Path, episodes: int) -> None:
    """Drop the log rows a resumed run will write again (those past its checkpoint)."""
    if not path.exists():
        return
    rows = [x for x in path.read_text().splitlines() if x.strip()]
    kept = [x for x in rows if json.loads(x).get("at_episode", 0) <= episodes]
    if len(kept) < len(rows):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(x + "\n" for x in kept))
        os.replace(tmp, path)


# --- command line ----------------------------------------------------------------------------
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mapexrl.rl.plus", description=__doc__.split("\n")[0])
    p.add_argument("variant", choices=VARIANTS)
    p.add_argument("--out", help="run folder (default weights/policies/<variant>)")
    p.add_argument("--profile", choices=sorted(PROFILES), default="full")
    p.add_argument("--algorithm", choices=sorted(LEARNERS))
    p.add_argument("--hours", type=float, help="wall-clock cap over all invocations")
    p.add_argument("--decisions", type=int, help="total decisions")
    p.add_argument("--threads", type=int)
    p.add_argument("--bf16", action="store_true", help="bf16 autocast in the gradient steps")
    p.add_argument("--bc-weight", type=float, dest="bc_weight_finetune",
                   help="SAC: behaviour-cloning weight on the seeded transitions while fine-tuning")
    p.add_argument("--predictor", help=f"a registry predictor name, or {HELD_OUT_KTH}")
    p.add_argument("--teacher", choices=TEACHERS, help="who seeds the buffer and is cloned")
    p.add_argument("--data", help="folder of KTH maps")
    args = p.parse_args(argv)
    cfg = PROFILES[args.profile]
    over = {"algorithm": args.algorithm, "max_hours": args.hours, "total_decisions": args.decisions,
            "threads": args.threads, "predictor": args.predictor, "bf16": args.bf16 or None,
            "bc_weight_finetune": args.bc_weight_finetune, "teacher": args.teacher}
    cfg = replace(cfg, **{k: v for k, v in over.items() if v is not None})
    try:
        path = train_plus(args.variant, args.out, cfg, data_dir=args.data)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
