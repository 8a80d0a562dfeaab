"""One module per ``coglance`` subcommand; each exposes ``register(subparsers)``."""

from __future__ import annotations

from mission.commands import eval as eval_command
from mission.commands import export, sim, train, validate

__all__ = ["COMMANDS"]

#: Registered in this order in ``coglance --help``.
COMMANDS = (validate, sim, train, eval_command, export)
