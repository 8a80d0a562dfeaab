"""Running a PyTorch network on frames with the same pre/post-processing as on board."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from coglance.perception.decode import RawPredictions, decode_centrenet
from coglance.perception.letterbox import letterbox, to_input_tensor
from coglance.perception.model_card import ModelCard
from coglance.perception.models.centernet import OUTPUT_NAMES, CentreNet, InferenceHead

__all__ = ["TorchPredictor"]


class TorchPredictor:
    """Batched inference of a :class:`CentreNet` through :func:`decode_centrenet`."""

    def __init__(self, net: CentreNet, card: ModelCard, *, device: str = "cpu") -> None:
        self.head = InferenceHead(net).eval()
        self.card = card
        self.device = torch.device(device)
        self.names = OUTPUT_NAMES[card.task]

    @torch.no_grad()
    def predict_raw(
        self, images_bgr: Sequence[np.ndarray], *, threshold: float, max_det: int = 100
    ) -> list[RawPredictions]:
        h, w = self.card.input_hw
        boxes = [letterbox(im, w, h, self.card.pad_value) for im in images_bgr]
        x = torch.from_numpy(np.concatenate([to_input_tensor(b[0]) for b in boxes]))
        x = x.to(self.device).contiguous(memory_format=torch.channels_last)
        outs = [o.float().cpu().numpy() for o in self.head(x)]
        result = []
        for i, (_, lb) in enumerate(boxes):
            one = {n: o[i : i + 1] for n, o in zip(self.names, outs, strict=True)}
            result.append(
                decode_centrenet(
                    one,
                    letterbox=lb,
                    stride=self.card.stride,
                    proto_stride=self.card.proto_stride,
                    threshold=threshold,
                    max_det=max_det,
                )
            )
        return result
