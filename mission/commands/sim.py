"""``coglance sim …``: the embedded simulators and the dataset tools, one module each.

Each module in :data:`SIM_COMMANDS` exposes ``register(subparsers)`` like a top-level
command module; they appear as ``coglance sim <name>``.
"""

from __future__ import annotations

import argparse

from coglance.mission.commands import (
    sim_dataset,
    sim_drone,
    sim_fidelity,
    sim_obstacles,
    sim_preview,
    sim_px4,
)

__all__ = ["SIM_COMMANDS", "register"]

#: ``coglance sim`` subcommand modules (added as the simulators land).
SIM_COMMANDS: tuple = (sim_drone, sim_px4, sim_fidelity, sim_dataset, sim_preview, sim_obstacles)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "sim",
        help="run a simulated robot or build data from the simulated world",
        description="Simulators and dataset tools for the embedded default world.",
    )
    inner = p.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    for module in SIM_COMMANDS:
        module.register(inner)
