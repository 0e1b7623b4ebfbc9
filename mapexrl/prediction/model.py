"""The compact inpainting network: a U-Net on the 0.2 m predictor grid with a dilated bottleneck.

Input [B, 2, h, w]: per 0.2 m cell the fractions (0..1) of occupied and of unknown simulator
cells. Output [B, 1, h, w]: wall logits. Three 2x poolings bring the receptive field of the
bottleneck's dilated convolutions (dilation 1, 2, 4, 8 at 1.6 m/cell) to tens of metres,
building scale. Sizes need not be multiples of 8: inputs are padded (as unknown) and cropped back.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from .ffc import FFCConfig, FFCUNet
from .layers import conv_block, pad_unknown


@dataclass(frozen=True)
class ModelConfig:
    base_channels: int = 12
    """Channels at full resolution; doubled at each of the 3 poolings."""
    dilations: tuple[int, ...] = (1, 2, 4, 8)
    """Residual dilated 3x3 convolutions in the bottleneck."""

    def to_dict(self) -> dict:
        return asdict(self)


class _Dilated(nn.Module):
    def __init__(self, c: int, d: int):
        super().__init__()
        self.conv = nn.Conv2d(c, c, 3, padding=d, dilation=d, bias=False)
        self.bn = nn.BatchNorm2d(c)

    def forward(self, x):
        return F.relu(x + self.bn(self.conv(x)))


class MapUNet(nn.Module):
    """Observed map (2 channels) -> wall logits, on the 0.2 m grid."""

    def __init__(self, cfg: ModelConfig = ModelConfig()):
        super().__init__()
        c = cfg.base_channels
        self.cfg = cfg
        self.enc0 = conv_block(2, c)
        self.enc1 = conv_block(c, 2 * c)
        self.enc2 = conv_block(2 * c, 4 * c)
        self.down3 = nn.Sequential(nn.Conv2d(4 * c, 8 * c, 1, bias=False), nn.BatchNorm2d(8 * c),
                                   nn.ReLU(inplace=True))
        self.mid = nn.Sequential(*[_Dilated(8 * c, d) for d in cfg.dilations])
        self.dec2 = conv_block(8 * c + 4 * c, 4 * c)
        self.dec1 = conv_block(4 * c + 2 * c, 2 * c)
        self.dec0 = conv_block(2 * c + c, c)
        self.head = nn.Conv2d(c, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        x = pad_unknown(x, 8)
        e0 = self.enc0(x)
        e1 = self.enc1(F.max_pool2d(e0, 2))
        e2 = self.enc2(F.max_pool2d(e1, 2))
        m = self.mid(self.down3(F.max_pool2d(e2, 2)))
        d2 = self.dec2(torch.cat([F.interpolate(m, scale_factor=2.0, mode="nearest"), e2], 1))
        d1 = self.dec1(torch.cat([F.interpolate(d2, scale_factor=2.0, mode="nearest"), e1], 1))
        d0 = self.dec0(torch.cat([F.interpolate(d1, scale_factor=2.0, mode="nearest"), e0], 1))
        return self.head(d0)[..., :h, :w]


def n_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


class WeightsError(ValueError):
    """A weights file that is missing, unreadable or of another architecture (the message names
    the file and what was expected)."""


def network_from_config(model: dict) -> nn.Module:
    """The network a manifest's ``model`` entry describes: ``arch`` ``"ffc_unet"``
    (:class:`.ffc.FFCUNet`) or, without ``arch``, the compact :class:`MapUNet`."""
    d = {k: tuple(v) if isinstance(v, list) else v for k, v in model.items()}
    arch = d.pop("arch", "unet")
    if arch == "ffc_unet":
        return FFCUNet(FFCConfig(**d))
    if arch == "unet":
        return MapUNet(ModelConfig(**d))
    raise WeightsError(f"unknown predictor architecture {arch!r} (expected 'unet' or 'ffc_unet')")


def load_network(path, model: dict) -> nn.Module:
    """Build the network of ``model`` and load ``path`` into it, or one clear :class:`WeightsError`
    naming the file: missing, truncated / not a torch file, or weights of another architecture."""
    path = Path(path)
    net = network_from_config(model)
    if not path.is_file():
        raise WeightsError(f"{path}: predictor weights missing")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:   # truncated zip, empty file, pickle of something else
        raise WeightsError(f"{path}: not a readable torch weights file ({type(e).__name__}); "
                           f"expected the state dict of a {type(net).__name__}") from None
    if not isinstance(state, dict):
        raise WeightsError(f"{path}: holds a {type(state).__name__}, expected a state dict")
    try:
        net.load_state_dict(state)
    except RuntimeError:
        want = sum(p.numel() for p in net.parameters())
        got = sum(v.numel() for v in state.values() if hasattr(v, "numel"))
        raise WeightsError(f"{path}: weights of another architecture ({len(state)} tensors, "
                           f"{got} values) where the manifest describes a {type(net).__name__} "
                           f"{model} ({want} parameters)") from None
    return net
