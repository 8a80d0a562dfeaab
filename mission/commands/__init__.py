"""One module per ``coglance`` subcommand; each exposes ``register(subparsers)``."""

from __future__ import annotations

from coglance.mission.commands import (
    calibrate,
    compare,
    distill_report,
    export,
    ground_agent,
    run,
    sim,
    teach,
    train,
    validate,
)
from coglance.mission.commands import eval as eval_command

__all__ = ["COMMANDS"]

#: Registered in this order in ``coglance --help``.
COMMANDS = (
    validate,
    run,
    compare,
    calibrate,
    train,
    eval_command,
    export,
    teach,
    distill_report,
    ground_agent,
    sim,
)
