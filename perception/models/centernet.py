"""The onboard networks: a small single-shot, anchor-free centre detector.

One network shape serves both models (:class:`CentreNet`):

* a depthwise-separable backbone to stride 32 with a global-context branch (the
  platform label of an occlusion depends on what is around it),
* a top-down feature pyramid back to stride 8 (4 for stride-4 heads),
* heads at stride 8 (or 4, :attr:`Architecture.head_stride`): an *objectness centre
  heatmap* (one channel: "an object is centred here"), a *class softmax* (platform
  label, or person/distractor), a box as distances to its four sides, and — occlusion
  model only — *mask coefficients* that combine *prototype masks* predicted at stride
  4 (as in YOLACT / YOLO-seg).

An instance is a local maximum of the heatmap; its mask is
``sigmoid(coefficients · prototypes)`` cropped to its box. Touching occluders are
separate instances because each has its own centre, taken at the point deepest inside
its mask, and its own coefficients.

:meth:`CentreNet.forward` returns the raw training tensors; :class:`InferenceHead`
wraps a network with the output activations for export (see
:data:`OUTPUT_NAMES`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from coglance.perception.data.samples import Task
from coglance.perception.models.blocks import ConvBNAct, DWResidual, DWSeparable

__all__ = ["OUTPUT_NAMES", "Architecture", "CentreNet", "InferenceHead", "build_model"]

#: ONNX output names in order, per task: heat (B,1,h,w) objectness in [0, 1];
#: cls (B,K,h,w) softmax; box (B,4,h,w) distances left/top/right/bottom in input
#: pixels; coef (B,M,h,w) mask coefficients; protos (B,M,H/4,W/4) prototype masks.
OUTPUT_NAMES = {
    Task.OCCLUSION: ("heat", "cls", "box", "coef", "protos"),
    Task.DETECTOR: ("heat", "cls", "box"),
}

# Initial objectness bias: sigmoid(-2.19) ≈ 0.1, CenterNet's choice, keeps the
# early focal loss from being swamped by the background.
_HEAT_BIAS = -2.19


@dataclass(frozen=True, kw_only=True)
class Architecture:
    """Network hyper-parameters (stored in the model card to rebuild it)."""

    widths: tuple[int, int, int, int, int] = (16, 32, 64, 96, 128)
    depths: tuple[int, int, int, int] = (1, 2, 2, 2)
    neck: int = 64
    head: int = 64
    protos: int = 16
    #: Output stride of the heads: 8, or 4 for small objects (people 5–10 px wide in
    #: 320×240 frames): the pyramid then goes down to stride 4 as well.
    head_stride: int = 8

    def __post_init__(self) -> None:
        if self.head_stride not in (4, 8):
            raise ValueError(f"head_stride must be 4 or 8, got {self.head_stride}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Architecture:
        return cls(
            widths=tuple(d["widths"]),  # type: ignore[arg-type]
            depths=tuple(d["depths"]),  # type: ignore[arg-type]
            neck=int(d["neck"]),
            head=int(d["head"]),
            protos=int(d["protos"]),
            head_stride=int(d.get("head_stride", 8)),  # cards before it existed: 8
        )


def _stage(c_in: int, c_out: int, depth: int, dilate_last: bool = False) -> nn.Sequential:
    blocks: list[nn.Module] = [DWSeparable(c_in, c_out, s=2)]
    for i in range(depth):
        blocks.append(DWResidual(c_out, dilated=dilate_last and i == depth - 1))
    return nn.Sequential(*blocks)


class CentreNet(nn.Module):
    """The network; ``task`` decides whether the mask branch exists."""

    proto_stride = 4

    def __init__(self, task: Task, num_classes: int, arch: Architecture) -> None:
        super().__init__()
        self.task = task
        self.num_classes = num_classes
        self.arch = arch
        self.stride = arch.head_stride
        w0, w1, w2, w3, w4 = arch.widths
        d1, d2, d3, d4 = arch.depths
        n, h = arch.neck, arch.head
        self.stem = ConvBNAct(3, w0, 3, 2)  # /2
        self.s4 = _stage(w0, w1, d1)  # /4
        self.s8 = _stage(w1, w2, d2)  # /8
        self.s16 = _stage(w2, w3, d3, dilate_last=True)  # /16
        self.s32 = _stage(w3, w4, d4, dilate_last=True)  # /32
        self.context = nn.Sequential(nn.Conv2d(w4, w4, 1), nn.ReLU(inplace=True))
        self.lat32 = ConvBNAct(w4, n, 1)
        self.lat16 = ConvBNAct(w3, n, 1)
        self.lat8 = ConvBNAct(w2, n, 1)
        self.smooth16 = DWSeparable(n, n)
        self.smooth8 = DWSeparable(n, n)
        self.head_stem = DWSeparable(n, h)
        self.heat_branch = DWSeparable(h, h)
        self.heat = nn.Conv2d(h, 1, 1)
        self.cls = nn.Conv2d(h, num_classes, 1)
        self.box_branch = DWSeparable(h, h)
        self.box = nn.Conv2d(h, 4, 1)
        assert self.heat.bias is not None
        nn.init.constant_(self.heat.bias, _HEAT_BIAS)
        if task is Task.OCCLUSION or self.stride == 4:
            self.lat4 = ConvBNAct(w1, n, 1)
        if self.stride == 4:
            self.smooth4 = DWSeparable(n, n)
        if task is Task.OCCLUSION:
            self.coef = nn.Conv2d(h, arch.protos, 1)
            self.proto = nn.Sequential(DWSeparable(n, n), nn.Conv2d(n, arch.protos, 1))

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw outputs: ``heat_logit``, ``cls_logit``, ``box`` (pixels), ``coef``, ``protos``.

        Parameters
        ----------
        x
            ``(B, 3, H, W)`` RGB in ``[0, 1]``, ``H`` and ``W`` multiples of 32.
        """
        x = self.stem(x)
        f4 = self.s4(x)
        f8 = self.s8(f4)
        f16 = self.s16(f8)
        f32 = self.s32(f16)
        f32 = f32 + self.context(f32.mean(dim=(2, 3), keepdim=True))
        p = self.lat32(f32)
        p = self.smooth16(self.lat16(f16) + F.interpolate(p, scale_factor=2.0, mode="nearest"))
        p8 = self.smooth8(self.lat8(f8) + F.interpolate(p, scale_factor=2.0, mode="nearest"))
        p4 = None
        if self.task is Task.OCCLUSION or self.stride == 4:
            p4 = self.lat4(f4) + F.interpolate(p8, scale_factor=2.0, mode="nearest")
        hs = self.head_stem(self.smooth4(p4) if self.stride == 4 else p8)
        hb = self.heat_branch(hs)
        bb = self.box_branch(hs)
        out = {
            "heat_logit": self.heat(hb),
            "cls_logit": self.cls(hb),
            # Softplus keeps distances positive without exp's early blow-ups.
            "box": F.softplus(self.box(bb)) * self.stride,
        }
        if self.task is Task.OCCLUSION:
            out["coef"] = self.coef(bb)
            out["protos"] = self.proto(p4)
        return out


class InferenceHead(nn.Module):
    """A network with its output activations, returning the tuple of :data:`OUTPUT_NAMES`."""

    def __init__(self, net: CentreNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        o = self.net(x)
        heat = torch.sigmoid(o["heat_logit"])
        cls = torch.softmax(o["cls_logit"], dim=1)
        if self.net.task is Task.OCCLUSION:
            return heat, cls, o["box"], o["coef"], o["protos"]
        return heat, cls, o["box"]


def build_model(task: Task, class_names: Sequence[str], arch: Architecture) -> CentreNet:
    """A freshly initialised network for a task and its classes."""
    return CentreNet(task, len(class_names), arch)
