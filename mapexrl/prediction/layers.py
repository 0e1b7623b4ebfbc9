"""Building blocks shared by the predictor networks (:mod:`.model`, :mod:`.ffc`)."""
from __future__ import annotations

import torch
import torch.nn as nn


def conv_block(cin: int, cout: int) -> nn.Sequential:
    """Two 3x3 convolutions, each with batch norm and ReLU: one U-Net stage."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


def pad_unknown(x: torch.Tensor, multiple: int) -> torch.Tensor:
    """[B, 2, h, w] inputs padded at the bottom and right to multiples of ``multiple`` with
    unknown cells (occupied fraction 0, unknown fraction 1), keeping channels-last."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if not (ph or pw):
        return x
    pad = torch.zeros(x.shape[0], 2, h + ph, w + pw, dtype=x.dtype, device=x.device)
    pad[:, 1] = 1.0
    pad[:, :, :h, :w] = x
    if x.is_contiguous(memory_format=torch.channels_last):
        pad = pad.contiguous(memory_format=torch.channels_last)
    return pad
