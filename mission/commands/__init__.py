"""One module per ``coglance`` subcommand; each exposes ``register(subparsers)``."""

from __future__ import annotations

from mission.commands import calibrate, ground_agent, sim, teach, validate

__all__ = ["COMMANDS"]

#: Registered in this order in ``coglance --help``.
COMMANDS = (validate, calibrate, ground_agent, sim, teach)
