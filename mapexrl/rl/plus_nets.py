"""Slot-structured networks of MapExRL+ (issue 15, item 3; docs/deviations.md, "MapExRL+").

Every network scores each of the N slots with **one head shared by all slots**, from
``[the slot's features, its validity flag, the map features, B_r]`` (:class:`SlotEncoder`), so a
network is equivariant to permuting the slots: it prefers a frontier for its features, not for
its position in the list (the paper's MLP over the concatenated slots took slot 3 in 71 % of
decisions).

| network | output | used by |
|---|---|---|
| :class:`SlotActor` | per slot the mean and log std of a tanh-Gaussian action dimension | SAC |
| :class:`SlotCritic` | per slot two values q_i (twin critics) | SAC |
| :class:`SlotQNet` | per slot one value q_i | masked double DQN (the documented fallback) |

The SAC critic's Q(s, a) is q_{argmax a}(s), the value of the chosen slot: it does not depend on
the action's other dimensions (the paper's critic moved by 27-33 points when only they
changed). The actor is trained through the relaxation ``sum_i softmax(a / T)_i q_i(s)`` over the
valid slots (:meth:`SlotCritic.soft_q`), which is differentiable in ``a``.

Observations are the dicts of :func:`mapexrl.rl.slots.plus_observation` as float tensors with a
batch dimension (:func:`as_batch`).
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from .slots import SLOT_FEATURES

LOG_STD_RANGE = (-5.0, 1.0)


OBS_KEYS = ("map", "slots", "valid", "budget")


def as_tensors(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """Batched observation arrays -> float tensors (the map image scaled to 0..1)."""
    out = {k: torch.as_tensor(arrays[k]) for k in OBS_KEYS}
    out["map"] = out["map"].float() / 255.0
    return out


def as_batch(obs: dict | list[dict]) -> dict[str, torch.Tensor]:
    """One observation dict or a list of them -> :func:`as_tensors` with a batch axis."""
    obs = [obs] if isinstance(obs, dict) else obs
    return as_tensors({k: np.stack([o[k] for o in obs]) for k in OBS_KEYS})


def masked(values: torch.Tensor, valid: torch.Tensor, fill: float = -math.inf) -> torch.Tensor:
    """``values`` with ``fill`` in the invalid slots (a row without a valid slot keeps every
    slot, so that its softmax and argmax stay finite; such rows are terminal and weigh 0)."""
    ok = valid > 0.5
    ok = ok | ~ok.any(dim=-1, keepdim=True)
    return values.masked_fill(~ok, fill)


def chosen_slot(scores: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """int64 [B]: the argmax of ``scores`` over the valid slots."""
    return masked(scores, valid).argmax(dim=-1)


class SlotEncoder(nn.Module):
    """Map encoder (the paper's 3 conv + 1 FC) and the per-slot inputs of the shared head.

    Args:
        channels: output channels of the three convolutions (kernels 8/4/3, strides 4/2/2).
        map_features: size of the map embedding.
    """

    def __init__(self, channels: tuple[int, int, int] = (16, 32, 32), map_features: int = 64):
        super().__init__()
        c1, c2, c3 = channels
        self.cnn = nn.Sequential(
            nn.Conv2d(1, c1, 8, stride=4), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=2), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros(1, 1, 128, 128)).shape[1]
        self.fc = nn.Sequential(nn.Linear(n_flat, map_features), nn.ReLU())
        self.out_dim = len(SLOT_FEATURES) + 1 + map_features + 1

    def forward(self, obs: dict) -> torch.Tensor:
        """float [B, N, out_dim]: per slot [features, valid, map features, B_r / B]."""
        m = self.fc(self.cnn(obs["map"]))
        n = obs["slots"].shape[1]
        return torch.cat([obs["slots"], obs["valid"].unsqueeze(-1),
                          m.unsqueeze(1).expand(-1, n, -1),
                          obs["budget"].unsqueeze(1).expand(-1, n, -1)], dim=-1)


def slot_head(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """The MLP applied to every slot's input alike (last axis)."""
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    return nn.Sequential(*layers, nn.Linear(d, out_dim))


class SlotNet(nn.Module):
    """An encoder and a shared slot head with ``out_dim`` outputs per slot."""

    def __init__(self, out_dim: int, channels=(16, 32, 32), map_features: int = 64,
                 hidden: tuple[int, ...] = (128, 128)):
        super().__init__()
        self.encoder = SlotEncoder(tuple(channels), map_features)
        self.head = slot_head(self.encoder.out_dim, tuple(hidden), out_dim)

    def per_slot(self, obs: dict) -> torch.Tensor:
        """float [B, N, out_dim]."""
        return self.head(self.encoder(obs))


class SlotActor(SlotNet):
    """SAC's actor: per slot a tanh-Gaussian action dimension; the argmax over the valid slots
    is the frontier driven to."""

    def __init__(self, **kw):
        super().__init__(2, **kw)

    def forward(self, obs: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean [B, N], log std [B, N])."""
        out = self.per_slot(obs)
        return out[..., 0], out[..., 1].clamp(*LOG_STD_RANGE)

    def deterministic_slot(self, obs: dict) -> torch.Tensor:
        mean, _ = self(obs)
        return chosen_slot(mean, obs["valid"])

    def sample(self, obs: dict, generator: torch.Generator | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action in [-1, 1]^N and its log probability summed over the valid
        slots (the padded dimensions change nothing, so they carry no entropy)."""
        return self.sample_from(*self(obs), obs["valid"], generator)

    @staticmethod
    def sample_from(mean: torch.Tensor, log_std: torch.Tensor, valid: torch.Tensor,
                    generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`sample` from the actor's outputs (mean, log std) of a batch."""
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        u = mean + log_std.exp() * noise
        a = torch.tanh(u)
        logp = (-0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi)
                - 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u)))
        return a, (logp * (valid > 0.5)).sum(-1)


class SlotCritic(SlotNet):
    """SAC's twin critics on one encoder: per slot two values q_i(s)."""

    def __init__(self, **kw):
        super().__init__(2, **kw)

    def forward(self, obs: dict) -> torch.Tensor:
        """float [B, N, 2]: per-slot values of the two critics."""
        return self.per_slot(obs)

    def q(self, obs: dict, slot: torch.Tensor) -> torch.Tensor:
        """float [B, 2]: Q of taking ``slot`` (int64 [B])."""
        return self(obs).gather(1, slot.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)

    def hard_q(self, obs: dict, action: torch.Tensor) -> torch.Tensor:
        """float [B, 2]: Q(s, a) = q_{argmax a}(s), the value of the chosen slot."""
        return self.q(obs, chosen_slot(action, obs["valid"]))

    def soft_q(self, obs: dict, action: torch.Tensor, temperature: float,
               values: torch.Tensor | None = None) -> torch.Tensor:
        """float [B, 2]: sum_i softmax(a / T)_i q_i(s) over the valid slots (the actor's
        differentiable stand-in for :meth:`hard_q`)."""
        values = self(obs) if values is None else values
        w = torch.softmax(masked(action / temperature, obs["valid"]), dim=-1)
        return (w.unsqueeze(-1) * values).sum(1)


class SlotQNet(SlotNet):
    """The fallback's Q-network: per slot one value q_i(s) (masked double DQN)."""

    def __init__(self, **kw):
        super().__init__(1, **kw)

    def forward(self, obs: dict) -> torch.Tensor:
        """float [B, N]."""
        return self.per_slot(obs)[..., 0]
