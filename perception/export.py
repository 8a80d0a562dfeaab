"""Export a trained checkpoint to ONNX for the onboard runtime, and check it.

The exported graph is :class:`~perception.models.centernet.InferenceHead`: input
``images`` ``(1, 3, H, W)`` float32 RGB in ``[0, 1]`` (letterboxed), outputs
:data:`~perception.models.centernet.OUTPUT_NAMES`. The model card is stored as ONNX
metadata (key :data:`~perception.model_card.ONNX_METADATA_KEY`), so the ``.onnx`` file
alone is a complete onboard model. After writing, the same inputs run through PyTorch
and onnxruntime and every output must agree within tolerance, else the export fails.
"""

from __future__ import annotations

import io
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coglance.errors import PerceptionError
from coglance.perception.model_card import ONNX_METADATA_KEY
from coglance.perception.models.centernet import OUTPUT_NAMES, InferenceHead
from coglance.perception.training.checkpoint import load_network

__all__ = ["ExportReport", "export_onnx"]

log = logging.getLogger(__name__)

OPSET = 17


@dataclass(frozen=True, kw_only=True)
class ExportReport:
    """What was written and how closely onnxruntime reproduces PyTorch.

    ``max_abs_diff`` maps each output name to the largest absolute difference over the
    check inputs; every element had to meet ``|onnx − torch| ≤ tolerance · (1 + |torch|)``
    (outputs range from probabilities to box sizes in pixels).
    """

    path: Path
    size_bytes: int
    max_abs_diff: dict[str, float]
    tolerance: float
    inputs_checked: int


def export_onnx(
    checkpoint: Path, onnx_path: Path, *, tolerance: float = 1e-3, check_inputs: int = 3
) -> ExportReport:
    """Write ``onnx_path`` from ``checkpoint`` and verify it against PyTorch.

    Raises
    ------
    PerceptionError
        The checkpoint is unusable, the export fails, or ONNX and PyTorch disagree by
        more than ``tolerance`` on any output.
    """
    import onnx
    import onnxruntime as ort
    import torch

    net, card = load_network(checkpoint)
    head = InferenceHead(net).eval()
    h, w = card.input_hw
    names = list(OUTPUT_NAMES[card.task])
    gen = torch.Generator().manual_seed(0)
    inputs = [torch.rand(1, 3, h, w, generator=gen) for _ in range(check_inputs)]
    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
            torch.onnx.export(
                head,
                (inputs[0],),
                buf,  # type: ignore[arg-type]  # the TorchScript exporter takes file objects
                dynamo=False,
                opset_version=OPSET,
                input_names=["images"],
                output_names=names,
                do_constant_folding=True,
            )
        model = onnx.load_from_string(buf.getvalue())
        entry = model.metadata_props.add()
        entry.key = ONNX_METADATA_KEY
        entry.value = card.to_json()
        model.doc_string = f"Co-GLANCE {card.task.value} model, classes {list(card.class_names)}"
        onnx.checker.check_model(model)
    except Exception as exc:
        raise PerceptionError(f"{checkpoint}: ONNX export failed: {exc}") from exc
    data = model.SerializeToString()
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(data, so, providers=["CPUExecutionProvider"])
    worst = dict.fromkeys(names, 0.0)
    excess = dict.fromkeys(names, 0.0)
    with torch.no_grad():
        for x in inputs:
            ref = [t.numpy() for t in head(x)]
            got = sess.run(names, {"images": x.numpy()})
            for n, r, g in zip(names, ref, got, strict=True):
                if r.shape != g.shape:
                    raise PerceptionError(f"ONNX output {n} has shape {g.shape}, torch {r.shape}")
                diff = np.abs(r - g)
                worst[n] = max(worst[n], float(diff.max()))
                excess[n] = max(excess[n], float((diff / (1.0 + np.abs(r))).max()))
    bad = {n: worst[n] for n, e in excess.items() if e > tolerance}
    if bad:
        raise PerceptionError(
            f"ONNX and PyTorch outputs disagree beyond {tolerance} (relative to 1 + |value|): "
            + ", ".join(f"{n} by {d:.2e}" for n, d in bad.items())
        )
    onnx_path = Path(onnx_path)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = onnx_path.with_suffix(onnx_path.suffix + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(onnx_path)
    log.info("wrote %s (%d bytes); max |onnx - torch| %s", onnx_path, len(data), worst)
    return ExportReport(
        path=onnx_path,
        size_bytes=len(data),
        max_abs_diff=worst,
        tolerance=tolerance,
        inputs_checked=len(inputs),
    )
