"""The building-scale predictor: a U-Net whose coarsest stage holds fast Fourier convolutions.

Input [B, 2, h, w] on the 0.2 m predictor grid: per cell the fractions (0..1) of occupied and of
unknown simulator cells (as :class:`.model.MapUNet`). Output [B, 1, h, w]: wall logits.

Four 2x poolings bring the features to 1/16 resolution (3.2 m per cell); there, residual blocks
each add a local 3x3 convolution and a *Fourier unit* (LaMa's spectral transform, Suvorov et al.
2022): the features are taken to the 2-D real Fourier domain, mixed by a 1x1 convolution over
the stacked real and imaginary parts, and brought back. A Fourier unit sees the whole input at
once, so a prediction anywhere can use walls observed anywhere in the building, which the
dilated bottleneck of :class:`.model.MapUNet` (a few tens of metres) cannot.

The FFT runs in float32 even when the rest of the network runs in bfloat16 (CPU FFTs have no
bfloat16 kernel). Sizes need not be multiples of 16: inputs are padded as unknown and cropped
back.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from .layers import conv_block, pad_unknown

#: total down-sampling of the encoder (four 2x poolings)
STRIDE = 16


@dataclass(frozen=True)
class FFCConfig:
    widths: tuple[int, ...] = (8, 16, 32, 96, 192)
    """Channels at 1/1, 1/2, 1/4, 1/8 and 1/16 resolution. Narrow at full resolution, where a
    convolution costs most (measured on 2 idle cores, one member on the largest test map, bf16,
    channels-last: 16-32-64-128-192 takes 67 ms, 12-24-48-96-192 62 ms because oneDNN pads to
    16 channels, 8-16-32-96-192 37 ms; three members must fit in 150 ms)."""
    n_ffc_blocks: int = 4
    """Residual Fourier blocks at the coarsest resolution."""
    fourier_fraction: float = 0.5
    """Share of the coarsest channels that go through each block's Fourier unit."""

    def to_dict(self) -> dict:
        return {"arch": "ffc_unet", **asdict(self)}


class FourierUnit(nn.Module):
    """Global mixing: rfft2 -> 1x1 conv over [real, imag] channels -> BN -> ReLU -> irfft2."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(2 * cin, 2 * cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(2 * cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        dtype = x.dtype
        f = torch.fft.rfft2(x.float().contiguous(), norm="ortho")
        z = torch.cat([f.real, f.imag], 1).to(dtype)
        z = F.relu(self.bn(self.conv(z)))
        re, im = z.float().chunk(2, 1)
        return torch.fft.irfft2(torch.complex(re.contiguous(), im.contiguous()), s=(h, w),
                                norm="ortho").to(dtype)


class FFCResBlock(nn.Module):
    """x + BN(conv3x3(x) ++ FourierUnit(x)): local and image-wide paths side by side."""

    def __init__(self, c: int, fourier_fraction: float):
        super().__init__()
        cg = max(2, int(round(c * fourier_fraction)))
        self.local = nn.Conv2d(c, c - cg, 3, padding=1, bias=False)
        self.fourier = FourierUnit(c, cg)
        self.mix = nn.Conv2d(c, c, 1, bias=False)
        self.bn = nn.BatchNorm2d(c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.cat([self.local(x), self.fourier(x)], 1)
        return F.relu(x + self.bn(self.mix(F.relu(y))))


class FFCUNet(nn.Module):
    """Observed map (2 channels) -> wall logits, on the 0.2 m grid, image-wide receptive field."""

    def __init__(self, cfg: FFCConfig = FFCConfig()):
        super().__init__()
        if len(cfg.widths) != 5:
            raise ValueError(f"FFCConfig.widths needs 5 entries (1/1 .. 1/16), got {cfg.widths}")
        self.cfg = cfg
        w0, w1, w2, w3, w4 = cfg.widths
        self.enc = nn.ModuleList([conv_block(2, w0), conv_block(w0, w1), conv_block(w1, w2), conv_block(w2, w3)])
        self.down = nn.Sequential(nn.Conv2d(w3, w4, 1, bias=False), nn.BatchNorm2d(w4),
                                  nn.ReLU(inplace=True))
        self.mid = nn.Sequential(*[FFCResBlock(w4, cfg.fourier_fraction)
                                   for _ in range(cfg.n_ffc_blocks)])
        self.dec = nn.ModuleList([conv_block(w4 + w3, w3), conv_block(w3 + w2, w2), conv_block(w2 + w1, w1),
                                  conv_block(w1 + w0, w0)])
        self.head = nn.Conv2d(w0, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        x = pad_unknown(x, STRIDE)
        skips = []
        for i, enc in enumerate(self.enc):
            x = enc(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        x = self.mid(self.down(F.max_pool2d(x, 2)))
        for dec, skip in zip(self.dec, reversed(skips)):
            x = dec(torch.cat([F.interpolate(x, scale_factor=2.0, mode="nearest"), skip], 1))
        return self.head(x)[..., :h, :w]
