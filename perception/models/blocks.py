"""Building blocks: convolution + batch norm + ReLU, depthwise-separable convolutions.

ReLU rather than SiLU/Hardswish: it is the cheapest activation on a CPU in both
PyTorch (training) and onnxruntime (inference, fused into the convolution).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["ConvBNAct", "DWResidual", "DWSeparable"]


class ConvBNAct(nn.Sequential):
    """``k×k`` convolution (optionally grouped), batch norm, ReLU."""

    def __init__(self, c_in: int, c_out: int, k: int = 3, s: int = 1, groups: int = 1) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, k, s, k // 2, groups=groups, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )


class DWSeparable(nn.Sequential):
    """Depthwise ``3×3`` (stride ``s``) then pointwise ``1×1``, each with BN + ReLU."""

    def __init__(self, c_in: int, c_out: int, s: int = 1) -> None:
        super().__init__(ConvBNAct(c_in, c_in, 3, s, groups=c_in), ConvBNAct(c_in, c_out, 1))


class DWResidual(nn.Module):
    """A residual depthwise-separable block at constant width.

    Two depthwise ``3×3`` convolutions (one with dilation 2 when ``dilated``, which
    widens the receptive field for free) around a pointwise mix.
    """

    def __init__(self, c: int, dilated: bool = False) -> None:
        super().__init__()
        d = 2 if dilated else 1
        self.body = nn.Sequential(
            nn.Conv2d(c, c, 3, 1, d, dilation=d, groups=c, bias=False),
            nn.BatchNorm2d(c),
            ConvBNAct(c, c, 1),
            nn.Conv2d(c, c, 3, 1, 1, groups=c, bias=False),
            nn.BatchNorm2d(c),
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))
