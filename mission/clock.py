"""Mission time: what the event log, the planner's budgets and the live view count in."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["MissionClock"]


class MissionClock:
    """Mission seconds: wall time since start × the simulation speed-up (1 on robots)."""

    def __init__(
        self, speedup: float = 1.0, *, monotonic: Callable[[], float] = time.monotonic
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.speedup = float(speedup)
        self._monotonic = monotonic
        self._t0 = monotonic()

    def __call__(self) -> float:
        return (self._monotonic() - self._t0) * self.speedup

    def real_s(self, mission_s: float) -> float:
        """Wall seconds that ``mission_s`` of mission time take."""
        return mission_s / self.speedup
