"""Training of MapExRL+ and No-Pred+ (issue 15; docs/deviations.md, "MapExRL+").

Read top to bottom: the configuration, the maps, the replay buffer, the learners (SAC on
slot-structured networks, or the fallback masked double DQN), the episode loop, validation,
checkpoints, and :func:`train_plus`, the resumable entry point::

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
import torch.nn.functional as F
from scipy.stats import spearmanr
from tqdm.auto import tqdm

from ..artifacts import POLICY_FILE, POLICY_ROOT, code_version
from ..config import Config
from ..envs.common import StartSampler, resolve_maps
from ..generator import generate_floor_plan
from ..maps import Map, map_from_raw, split_ids
from ..prediction.sets import PREDICTOR_GENERATED_SEEDS
from ..registry import predictor_factory
from ..simulator import Simulator
from ..sources import GENERATED_SEEDS, generated_map
from ..starts import draw_eval_starts
from .plus_nets import (OBS_KEYS, SlotActor, SlotCritic, SlotQNet, as_batch, as_tensors,
                        chosen_slot, masked)
from .slots import SLOT_FEATURES, SLOTS, best_utility_frontier, empty_observation, \
    plus_observation, state_potential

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


# --- replay buffer ---------------------------------------------------------------------------
class ReplayBuffer:
    """Whole episodes of transitions; each observation stored once (obs row 0: the empty
    observation after an episode's end). Beyond ``capacity`` transitions the oldest episodes go.
    """

    KEYS = OBS_KEYS

    def __init__(self, capacity: int, n_slots: int):
        self.capacity, self.n_slots = capacity, n_slots
        cap_obs = capacity + 1
        e = empty_observation(n_slots)
        self.obs = {k: np.zeros((cap_obs,) + e[k].shape, e[k].dtype) for k in self.KEYS}
        self.n_obs = 1
        t = capacity
        self.obs_idx, self.next_idx = np.zeros(t, np.int64), np.zeros(t, np.int64)
        self.action, self.rule_slot = np.zeros(t, np.int64), np.zeros(t, np.int64)
        self.reward, self.done = np.zeros(t, np.float32), np.zeros(t, np.float32)
        self.mc_return, self.seeded = np.zeros(t, np.float32), np.zeros(t, bool)
        self.size = 0

    TRANSITION = ("obs_idx", "next_idx", "action", "rule_slot", "reward", "done", "mc_return",
                  "seeded")

    def add_episode(self, obs: list[dict], actions, rule_slots, rewards, gamma: float,
                    seeded: bool) -> None:
        """One episode: ``obs[t]`` is the observation at decision t (T of them), the episode
        ends after the last action."""
        T = len(actions)
        if T > self.capacity:
            raise ValueError(f"an episode of {T} decisions exceeds the buffer ({self.capacity})")
        if self.size + T > self.capacity:
            self._drop(self.size + T - self.capacity)
        o0 = self.n_obs
        for k in self.KEYS:
            self.obs[k][o0:o0 + T] = np.stack([o[k] for o in obs])
        self.n_obs += T
        s = slice(self.size, self.size + T)
        self.obs_idx[s] = np.arange(o0, o0 + T)
        self.next_idx[s] = np.r_[np.arange(o0 + 1, o0 + T), 0]
        self.action[s], self.rule_slot[s] = actions, rule_slots
        self.reward[s] = rewards
        self.done[s] = 0.0
        self.done[self.size + T - 1] = 1.0
        g, ret = 0.0, np.zeros(T, np.float32)
        for t in range(T - 1, -1, -1):
            g = rewards[t] + gamma * g
            ret[t] = g
        self.mc_return[s], self.seeded[s] = ret, seeded
        self.size += T

    def _drop(self, n: int) -> None:
        """Drop the oldest whole episodes holding at least ``n`` transitions."""
        ends = np.flatnonzero(self.done[:self.size] > 0.5)
        k = int(ends[np.searchsorted(ends, n - 1)]) + 1  # transitions kept from k on
        first_obs = int(self.obs_idx[k]) if k < self.size else self.n_obs
        shift = first_obs - 1
        for name in self.TRANSITION:
            arr = getattr(self, name)
            arr[:self.size - k] = arr[k:self.size].copy()
        for key in self.KEYS:
            self.obs[key][1:self.n_obs - shift] = self.obs[key][first_obs:self.n_obs].copy()
        self.size -= k
        self.n_obs -= shift
        self.obs_idx[:self.size] -= shift
        nz = self.next_idx[:self.size] > 0
        self.next_idx[:self.size][nz] -= shift

    def batch(self, idx: np.ndarray) -> dict:
        def obs_at(rows):
            return as_tensors({k: self.obs[k][rows] for k in self.KEYS})
        return {"obs": obs_at(self.obs_idx[idx]), "next_obs": obs_at(self.next_idx[idx]),
                **{k: torch.as_tensor(getattr(self, k)[idx]) for k in
                   ("action", "rule_slot", "reward", "done", "mc_return", "seeded")}}

    def state(self) -> dict:
        return {"size": self.size, "n_obs": self.n_obs,
                "obs": {k: v[:self.n_obs].copy() for k, v in self.obs.items()},
                **{k: getattr(self, k)[:self.size].copy() for k in self.TRANSITION}}

    def load(self, st: dict) -> None:
        self.size, self.n_obs = int(st["size"]), int(st["n_obs"])
        for k in self.KEYS:
            self.obs[k][:self.n_obs] = st["obs"][k]
        for k in self.TRANSITION:
            getattr(self, k)[:self.size] = st[k]


# --- learners --------------------------------------------------------------------------------
def _net_kwargs(cfg: PlusConfig) -> dict:
    return dict(channels=tuple(cfg.cnn_channels), map_features=cfg.map_features,
                hidden=tuple(cfg.hidden))


class Learner:
    """Networks, optimisers and the update rules of one algorithm."""

    def __init__(self, cfg: PlusConfig):
        self.cfg = cfg

    def autocast(self):
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.cfg.bf16)

    def state(self) -> dict:
        return {k: v.state_dict() for k, v in self.modules().items()}

    def load(self, st: dict) -> None:
        for k, v in self.modules().items():
            v.load_state_dict(st[k])

    def _polyak(self, net, target) -> None:
        with torch.no_grad():
            for p, q in zip(net.parameters(), target.parameters()):
                q.mul_(1 - self.cfg.tau).add_(p, alpha=self.cfg.tau)


class SACLearner(Learner):
    """SAC on the slot networks (module docstring of :mod:`.plus_nets`)."""

    def __init__(self, cfg: PlusConfig):
        super().__init__(cfg)
        kw = _net_kwargs(cfg)
        self.actor, self.critic, self.target = SlotActor(**kw), SlotCritic(**kw), SlotCritic(**kw)
        self.target.load_state_dict(self.critic.state_dict())
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(cfg.init_alpha)))
        lr = cfg.learning_rate
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.opt_alpha = torch.optim.Adam([self.log_alpha], lr=lr)

    def modules(self) -> dict:
        return {"actor": self.actor, "critic": self.critic, "target": self.target,
                "opt_actor": self.opt_actor, "opt_critic": self.opt_critic,
                "opt_alpha": self.opt_alpha, "log_alpha": _ParamHolder(self.log_alpha)}

    def act(self, obs: dict, gen: torch.Generator, explore: bool) -> int:
        with torch.no_grad():
            b = as_batch(obs)
            if not explore:
                return int(self.actor.deterministic_slot(b)[0])
            a, _ = self.actor.sample(b, gen)
            return int(chosen_slot(a, b["valid"])[0])

    def policy_scores(self, b: dict) -> torch.Tensor:
        return self.actor(b)[0]

    def slot_values(self, b: dict) -> torch.Tensor:
        return self.critic(b).min(-1).values

    def pretrain_step(self, batch: dict) -> dict:
        obs = batch["obs"]
        with self.autocast():
            mean, log_std = self.actor(obs)
            bc = self._bc(mean.float(), batch)
            std_loss = ((log_std.float() - math.log(self.cfg.bc_std)) ** 2 * obs["valid"]).mean()
            q = self.critic.q(obs, batch["action"]).float()
        critic_loss = F.mse_loss(q, batch["mc_return"].unsqueeze(-1).expand_as(q))
        self._step(self.opt_actor, bc + std_loss)
        self._step(self.opt_critic, critic_loss)
        self.target.load_state_dict(self.critic.state_dict())
        return {"bc_loss": float(bc.detach()), "critic_loss": float(critic_loss.detach())}

    def _bc(self, mean: torch.Tensor, batch: dict) -> torch.Tensor:
        """Cross-entropy of the rule's slot under softmax(mean / T) over the valid slots, on the
        seeded transitions of the batch."""
        logits = masked(mean / self.cfg.soft_temperature, batch["obs"]["valid"])
        ce = F.cross_entropy(logits, batch["rule_slot"].clamp(min=0), reduction="none")
        w = batch["seeded"].float()
        return (ce * w).sum() / w.sum().clamp(min=1.0)

    def update(self, batch: dict, gen: torch.Generator) -> dict:
        cfg, obs, nxt = self.cfg, batch["obs"], batch["next_obs"]
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad(), self.autocast():
            a2, logp2 = self.actor.sample(nxt, gen)
            q2 = self.target.hard_q(nxt, a2).float().min(-1).values
            y = batch["reward"] + cfg.gamma * (1 - batch["done"]) * (q2 - alpha * logp2.float())
        with self.autocast():
            values = self.critic(obs).float()
        q = values.gather(1, batch["action"].view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)
        critic_loss = F.mse_loss(q, y.unsqueeze(-1).expand_as(q))
        self._step(self.opt_critic, critic_loss)
        with self.autocast():
            mean, log_std = self.actor(obs)
            a, logp = self.actor.sample_from(mean, log_std, obs["valid"], gen)
        # the actor's gradient flows through the soft-argmax weights only: the per-slot values
        # (of this step's critic before its update) are constants for it
        q_pi = self.critic.soft_q(obs, a.float(), cfg.soft_temperature,
                                  values.detach()).min(-1).values
        logp = logp.float()
        actor_loss = (alpha * logp - q_pi).mean()
        if cfg.bc_weight_finetune > 0:
            actor_loss = actor_loss + cfg.bc_weight_finetune * self._bc(mean.float(), batch)
        self._step(self.opt_actor, actor_loss)
        n_valid = obs["valid"].sum(-1)
        alpha_loss = -(self.log_alpha * (logp + cfg.target_entropy_per_slot * n_valid).detach()).mean()
        self._step(self.opt_alpha, alpha_loss)
        self._polyak(self.critic, self.target)
        return {"critic_loss": float(critic_loss.detach()), "actor_loss": float(actor_loss.detach()),
                "alpha": float(alpha)}

    @staticmethod
    def _step(opt, loss) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def soft_sensitivity(self, b: dict, gen: torch.Generator) -> tuple[float, float]:
        """How much Q moves when only the non-argmax action dimensions change (the argmax kept):
        mean |delta| of the chosen slot's Q (0 by construction) and of the actor's soft-argmax
        relaxation."""
        with torch.no_grad():
            mean, _ = self.actor(b)
            a = torch.tanh(mean)
            k = chosen_slot(a, b["valid"])
            top = a.gather(1, k.view(-1, 1))
            other = -1 + (top + 1) * torch.rand(a.shape, generator=gen) * 0.999
            a2 = torch.where(torch.arange(a.shape[1]).view(1, -1) == k.view(-1, 1), a, other)
            values = self.critic(b)
            hard = (self.critic.hard_q(b, a) - self.critic.hard_q(b, a2)).abs().mean()
            soft = (self.critic.soft_q(b, a, self.cfg.soft_temperature, values)
                    - self.critic.soft_q(b, a2, self.cfg.soft_temperature, values)).abs().mean()
        return float(hard), float(soft)

    def export(self) -> dict:
        return {"actor": self.actor.state_dict()}


class _ParamHolder:
    """state_dict / load_state_dict for a bare parameter."""

    def __init__(self, p):
        self.p = p

    def state_dict(self):
        return {"value": self.p.detach().clone()}

    def load_state_dict(self, st):
        with torch.no_grad():
            self.p.copy_(st["value"])


class DQNLearner(Learner):
    """Masked double DQN on the same slot head (the issue's documented fallback)."""

    def __init__(self, cfg: PlusConfig):
        super().__init__(cfg)
        kw = _net_kwargs(cfg)
        self.q, self.target = SlotQNet(**kw), SlotQNet(**kw)
        self.target.load_state_dict(self.q.state_dict())
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg.learning_rate)
        self.decisions = 0  # set by the loop (epsilon schedule)

    def modules(self) -> dict:
        return {"q": self.q, "target": self.target, "opt": self.opt}

    def epsilon(self) -> float:
        c = self.cfg
        f = min(1.0, max(0, self.decisions - c.seed_decisions) / max(1, c.epsilon_decay_decisions))
        return c.epsilon_start + f * (c.epsilon_end - c.epsilon_start)

    def act(self, obs: dict, gen: torch.Generator, explore: bool) -> int:
        b = as_batch(obs)
        valid = np.flatnonzero(obs["valid"] > 0.5)
        if explore and float(torch.rand(1, generator=gen)) < self.epsilon():
            return int(valid[int(torch.randint(len(valid), (1,), generator=gen))])
        with torch.no_grad():
            return int(chosen_slot(self.q(b), b["valid"])[0])

    def policy_scores(self, b: dict) -> torch.Tensor:
        return self.q(b)

    def slot_values(self, b: dict) -> torch.Tensor:
        return self.q(b)

    def _margin(self, q: torch.Tensor, batch: dict) -> torch.Tensor:
        """DQfD: max_a [q_a + margin (a != rule)] - q_rule on the transitions with a rule slot."""
        obs, rule = batch["obs"], batch["rule_slot"]
        has = (rule >= 0) & batch["seeded"]
        if not has.any():
            return q.sum() * 0.0
        r = rule.clamp(min=0)
        bonus = torch.full_like(q, self.cfg.margin).scatter(1, r.view(-1, 1), 0.0)
        top = masked(q + bonus, obs["valid"]).max(-1).values
        return ((top - q.gather(1, r.view(-1, 1)).squeeze(1)) * has).sum() / has.sum()

    def pretrain_step(self, batch: dict) -> dict:
        with self.autocast():
            q = self.q(batch["obs"]).float()
        mc = F.smooth_l1_loss(q.gather(1, batch["action"].view(-1, 1)).squeeze(1), batch["mc_return"])
        margin = self._margin(q, batch)
        SACLearner._step(self.opt, mc + self.cfg.margin_weight * margin)
        self.target.load_state_dict(self.q.state_dict())
        return {"critic_loss": float(mc.detach()), "margin_loss": float(margin.detach())}

    def update(self, batch: dict, gen: torch.Generator) -> dict:
        cfg, nxt = self.cfg, batch["next_obs"]
        with torch.no_grad(), self.autocast():
            a2 = chosen_slot(self.q(nxt).float(), nxt["valid"])
            q2 = self.target(nxt).float().gather(1, a2.view(-1, 1)).squeeze(1)
            y = batch["reward"] + cfg.gamma * (1 - batch["done"]) * q2
        with self.autocast():
            q = self.q(batch["obs"]).float()
        td = F.smooth_l1_loss(q.gather(1, batch["action"].view(-1, 1)).squeeze(1), y)
        margin = self._margin(q, batch)
        SACLearner._step(self.opt, td + cfg.margin_weight_finetune * margin)
        self._polyak(self.q, self.target)
        return {"critic_loss": float(td.detach()), "margin_loss": float(margin.detach()), "epsilon": self.epsilon()}

    def soft_sensitivity(self, b, gen):
        return 0.0, 0.0  # a discrete action has no other dimensions

    def export(self) -> dict:
        return {"q": self.q.state_dict()}


LEARNERS = {"sac": SACLearner, "dqn": DQNLearner}


# --- episodes --------------------------------------------------------------------------------
def _generator(*counters: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(np.random.SeedSequence(counters).generate_state(1)[0]))


def run_plus_episode(sim: Simulator, start, choose, use_prediction: bool, cfg: PlusConfig,
                     on_decision=None) -> dict:
    """One episode from ``start``; ``choose(obs, slots, decision) -> (slot, rule_slot)``.
    Returns the observations, slots taken, rule slots, shaped rewards and the summary."""
    sim.reset(start)
    obs_list, actions, rules, rewards = [], [], [], []
    decision = sim.decide()
    while decision is not None:
        obs, slots = plus_observation(decision, sim.cfg, use_prediction)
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


# --- validation ------------------------------------------------------------------------------
def validate(learner, sims: dict, starts: dict, use_prediction: bool, cfg: PlusConfig,
             policy: bool = True) -> dict:
    """The deterministic policy (``policy=False``: the best-utility rule) on every validation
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
        rule_agree.append(slot == rule_slot(slots, decision))
        util = obs["slots"][ok, SLOT_FEATURES.index("utility")]
        if ok.sum() >= 3 and np.ptp(util) > 0 and np.ptp(q[ok]) > 0:
            corr.append(spearmanr(q[ok], util).statistic)
        spread.append(float(np.ptp(q[ok])))
        h, s = learner.soft_sensitivity(b, gen)
        hard.append(h)
        soft.append(s)

    def choose(obs, slots, decision):
        if not policy:
            return rule_slot(slots, decision), -1
        return learner.act(obs, gen, explore=False), -1

    for map_id, cells in starts.items():
        for cell in cells:
            ep = run_plus_episode(sims[map_id], cell, choose, use_prediction, cfg,
                                  diagnose if policy else None)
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
    _atomic_torch_save({"format": "mapexrl_plus/1", "variant": variant, "algorithm": cfg.algorithm,
                        "net": _net_kwargs(cfg), "slots": asdict(SLOTS[variant]),
                        "weights": learner.export(), "info": info}, path)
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
    buffer = ReplayBuffer(cfg.buffer_size, Config().scoring.top_n)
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
    predictor = predictor_factory(cfg.predictor)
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
                                         policy=False)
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
            rule = rule_slot(slots, decision)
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

        ep = run_plus_episode(sim_for(m), start, choose, use_prediction, cfg)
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
            v = validate(learner, val_sims, val_starts, use_prediction, cfg)
            v["decisions"] = state.decisions
            v["minus_rule"] = v["mean_reward"] - state.rule_validation["mean_reward"]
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
    p.add_argument("--predictor")
    p.add_argument("--data", help="folder of KTH maps")
    args = p.parse_args(argv)
    cfg = PROFILES[args.profile]
    over = {"algorithm": args.algorithm, "max_hours": args.hours, "total_decisions": args.decisions,
            "threads": args.threads, "predictor": args.predictor, "bf16": args.bf16 or None,
            "bc_weight_finetune": args.bc_weight_finetune}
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
