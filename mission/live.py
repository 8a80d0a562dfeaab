"""The live terminal view of a run: one status line per change, at most every
``interval_s`` otherwise (state, robots, tasks left, requests open, people found)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

__all__ = ["LiveView"]


def _xy(v: Any) -> str:
    if not v or v[0] is None:
        return "—"
    extra = ""
    if len(v) > 2:
        extra = f" {v[2]:.0f}m" if isinstance(v[2], float) else f" {v[2]}"
    return f"({v[0]:6.1f},{v[1]:6.1f}){extra}"


class LiveView:
    """Prints a compact status line; call it with the runner's status dicts."""

    def __init__(
        self,
        stream: TextIO | None = None,
        *,
        interval_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream or sys.stdout
        self.interval_s = interval_s
        self.clock = clock
        self._last = -1e9
        self._last_state: str | None = None

    def __call__(self, s: dict[str, Any]) -> None:
        now = self.clock()
        changed = s.get("state") != self._last_state or bool(s.get("note"))
        if not changed and now - self._last < self.interval_s:
            return
        self._last = now
        self._last_state = s.get("state")
        note = f"  {s['note']}" if s.get("note") else ""
        self.stream.write(
            f"[{s['t_s']:7.1f}s] {s['state']:<9} drone {_xy(s.get('drone'))}  "
            f"ground {_xy(s.get('ground'))}  tasks left {s['tasks_left']:3d}  "
            f"requests {s['requests_open']}  people {s['finds']}{note}\n"
        )
        self.stream.flush()
