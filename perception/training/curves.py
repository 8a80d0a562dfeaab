"""The training-curve figure (losses and validation metrics per epoch)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["plot_curves"]

_METRICS = (
    "val_precision",
    "val_recall",
    "val_f1",
    "val_allocation_accuracy",
    "val_accuracy",
    "val_joint_f1",
)


def plot_curves(rows: Sequence[Mapping[str, Any]], path: Path, *, title: str) -> None:
    """Write a two-panel PNG: training/validation loss, and validation metrics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for key, style in (("train_loss", "-"), ("val_loss", "--")):
        ax1.plot(epochs, [r[key] for r in rows], style, label=key.replace("_", " "))
    ax1.set_xlabel("epoch")
    ax1.set_ylabel("loss")
    ax1.set_yscale("log")
    ax1.legend()
    ax1.grid(alpha=0.3)
    metric_keys = [k for k in _METRICS if rows and k in rows[0]]
    for key in metric_keys:
        vals = [r[key] if r[key] is not None else float("nan") for r in rows]
        ax2.plot(epochs, vals, label=key[4:].replace("_", " "))
    ax2.set_xlabel("epoch")
    ax2.set_ylabel("validation metric")
    ax2.set_ylim(0, 1)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)
