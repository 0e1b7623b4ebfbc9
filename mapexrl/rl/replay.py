"""MapExRL+'s replay buffer: whole episodes, each observation stored once
(:mod:`mapexrl.rl.plus`)."""
from __future__ import annotations

import numpy as np
import torch

from .plus_nets import OBS_KEYS, as_tensors
from .slots import empty_observation


class ReplayBuffer:
    """Whole episodes of transitions; each observation stored once (obs row 0: the empty
    observation after an episode's end). Beyond ``capacity`` transitions the oldest episodes go.
    """

    KEYS = OBS_KEYS

    def __init__(self, capacity: int, n_slots: int, n_features: int | None = None):
        self.capacity, self.n_slots = capacity, n_slots
        cap_obs = capacity + 1
        e = empty_observation(n_slots)
        if n_features is not None:  # wider slot rows (the lookahead features)
            e["slots"] = np.zeros((n_slots, n_features), np.float32)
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
