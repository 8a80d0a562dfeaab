"""Checkpoints: the network's weights plus its model card, and (``last.pt``) the state
needed to resume training. Plain tensors and containers only, so they load with
``torch.load(weights_only=True)`` — no pickled code runs when a file is opened.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from coglance.errors import PerceptionError
from coglance.perception.model_card import ModelCard
from coglance.perception.models.centernet import Architecture, CentreNet, build_model

__all__ = ["CHECKPOINT_FORMAT", "load_checkpoint", "load_network", "save_checkpoint"]

CHECKPOINT_FORMAT = "coglance-checkpoint"


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write atomically (temporary file + rename), so a crash never leaves half a file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"format": CHECKPOINT_FORMAT, "version": 1, **payload}, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint; :class:`PerceptionError` if it is not one of ours."""
    path = Path(path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise PerceptionError(f"{path}: no such checkpoint") from exc
    except Exception as exc:  # torch raises many types for foreign or corrupt files
        raise PerceptionError(f"{path}: not a readable PyTorch checkpoint: {exc}") from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise PerceptionError(f"{path}: not a Co-GLANCE checkpoint (no '{CHECKPOINT_FORMAT}' tag)")
    return ck


def load_network(path: Path) -> tuple[CentreNet, ModelCard]:
    """The network (eval mode, CPU) and its card from a checkpoint."""
    ck = load_checkpoint(path)
    card = ModelCard.from_dict(ck["card"])
    net = build_model(card.task, card.class_names, Architecture.from_dict(card.architecture))
    try:
        net.load_state_dict(ck["model"])
    except RuntimeError as exc:
        raise PerceptionError(f"{path}: weights do not fit the architecture: {exc}") from exc
    return net.eval(), card
