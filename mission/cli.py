"""The ``coglance`` command line: parse, load, wire.

Conventions every subcommand follows:

* ``coglance SUBCOMMAND --help`` explains it; ``coglance --help`` lists them all.
* A user error (bad file, bad argument, a robot that refuses) prints one line,
  ``coglance: error: …``, to stderr and exits with status 2 — no traceback.
* Commands that report figures accept ``--json`` and then print one JSON document
  on stdout instead of the human-readable text.
* Logging is configured here only (``--log-level``); library modules just log.

Subcommands live one per module in :mod:`mission.commands`; each module exposes
``register(subparsers)`` and imports its heavy dependencies inside its handler, so
``coglance --help`` stays fast.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from coglance.errors import CoGlanceError
from coglance.mission.commands import COMMANDS

__all__ = ["build_parser", "main"]

log = logging.getLogger("coglance")

USER_ERROR = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coglance",
        description=(
            "Co-GLANCE: onboard mission planner for an aerial (PX4) and a ground (quadruped) "
            "robot searching cluttered sites for hidden people."
        ),
    )
    parser.add_argument(
        "--log-level",
        default="WARNING",
        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="logging threshold for messages on stderr (default: WARNING; INFO shows every "
        "command sent to a robot)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(args.func(args) or 0)
    except CoGlanceError as exc:
        message = " ".join(str(exc).split())
        print(f"coglance: error: {message}", file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt:
        print("coglance: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout closed early (``coglance … | head``): not an error of ours.
        sys.stdout = None  # type: ignore[assignment]
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
