"""The names ``uq`` exports exist, and the package exports what the controller uses."""

from __future__ import annotations

import importlib

import pytest

MODULES = [
    "coglance.uq",
    "coglance.uq.artifact",
    "coglance.uq.conformal",
    "coglance.uq.evaluation",
    "coglance.uq.inputs",
    "coglance.uq.report",
    "coglance.uq.risk",
    "coglance.uq.scores",
    "coglance.uq.synthetic",
    "coglance.uq.two_stage",
]


@pytest.mark.parametrize("name", MODULES)
def test_every_exported_name_exists(name: str) -> None:
    module = importlib.import_module(name)
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing and len(set(module.__all__)) == len(module.__all__)


def test_controller_entry_points_are_exported() -> None:
    from coglance import uq

    for n in ("load", "save", "calibrate", "Certified", "Abstained", "TwoStage", "evaluate"):
        assert n in uq.__all__
