"""The map encoder as an SB3 features extractor (paper section IV-B)."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class MapEncoderExtractor(BaseFeaturesExtractor):
    """Map encoder (3 conv + 1 FC -> ``map_features``) concatenated with the vector observations.

    SAC keeps separate extractors for the actor and the critic (``share_features_extractor=False``),
    as the paper does.

    Args:
        observation_space: a Dict with an image key ``"map"`` (1 x 128 x 128, uint8) and any number
            of 1-D Box keys, concatenated in sorted key order.
        channels: output channels of the three convolutions (kernels 8/4/3, strides 4/2/2).
        map_features: size of the map embedding (the paper's C = 256).
    """

    def __init__(self, observation_space: spaces.Dict, channels: tuple[int, int, int] = (16, 32, 32),
                 map_features: int = 256):
        vec_keys = sorted(k for k in observation_space.spaces if k != "map")
        n_vec = sum(int(np.prod(observation_space[k].shape)) for k in vec_keys)
        super().__init__(observation_space, features_dim=map_features + n_vec)
        c_in = observation_space["map"].shape[0]
        c1, c2, c3 = channels
        self.cnn = nn.Sequential(
            nn.Conv2d(c_in, c1, 8, stride=4), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=2), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros((1,) + observation_space["map"].shape)).shape[1]
        self.fc = nn.Sequential(nn.Linear(n_flat, map_features), nn.ReLU())
        self.vec_keys = vec_keys

    def forward(self, obs: dict) -> torch.Tensor:
        parts = [self.fc(self.cnn(obs["map"]))] + [obs[k].flatten(1) for k in self.vec_keys]
        return torch.cat(parts, dim=1)
