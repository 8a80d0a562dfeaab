"""One module per ``coglance`` subcommand; each exposes ``register(subparsers)``."""

from __future__ import annotations

from mission.commands import sim, teach, validate

__all__ = ["COMMANDS"]

#: Registered in this order in ``coglance --help``.
COMMANDS = (validate, sim, teach)
