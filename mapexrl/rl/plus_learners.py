"""MapExRL+'s learners on the slot networks of :mod:`.plus_nets`: SAC, and the fallback masked
double DQN. ``cfg`` is a :class:`mapexrl.rl.plus.PlusConfig`; every update draws its noise from
the generator it is given (:mod:`mapexrl.rl.plus` seeds one per episode)."""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from .plus_lookahead import build_net
from .plus_nets import SlotActor, SlotCritic, SlotQNet, as_batch, chosen_slot, masked


def net_kwargs(cfg: "PlusConfig") -> dict:
    return dict(channels=tuple(cfg.cnn_channels), map_features=cfg.map_features,
                hidden=tuple(cfg.hidden))


def make_net(cls: type, cfg: "PlusConfig"):
    """A slot network of class ``cls`` sized by ``cfg``; it reads the lookahead features
    (:mod:`.plus_lookahead`) when ``cfg.lookahead``."""
    return build_net(cls, **net_kwargs(cfg)) if cfg.lookahead else cls(**net_kwargs(cfg))


class Learner:
    """Networks, optimisers and the update rules of one algorithm."""

    def __init__(self, cfg: "PlusConfig"):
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

    def __init__(self, cfg: "PlusConfig"):
        super().__init__(cfg)
        self.actor, self.critic, self.target = (make_net(SlotActor, cfg), make_net(SlotCritic, cfg),
                                                make_net(SlotCritic, cfg))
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

    def __init__(self, cfg: "PlusConfig"):
        super().__init__(cfg)
        self.q, self.target = make_net(SlotQNet, cfg), make_net(SlotQNet, cfg)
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
