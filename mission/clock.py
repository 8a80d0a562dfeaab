"""Mission time: what the event log, the planner's budgets and the live view count in."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["MissionClock"]


class MissionClock:
    """Mission seconds: wall time since start × the pace (the simulation speed-up; 1 on
    robots).

    The pace can change while the clock runs (:meth:`pace`): mission time stays
    continuous and only its rate changes, so a mission clock can follow a vehicle whose
    own clock runs slower than asked (a lockstep PX4 SITL that cannot keep up with its
    speed factor on a busy machine).
    """

    def __init__(
        self, speedup: float = 1.0, *, monotonic: Callable[[], float] = time.monotonic
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self._monotonic = monotonic
        self._t0 = monotonic()
        #: (wall, mission time) where the current pace took over, and the pace; one
        #: tuple, replaced whole, so another thread never reads a torn state
        self._anchor = (self._t0, 0.0, float(speedup))

    @property
    def speedup(self) -> float:
        """Mission seconds per wall second now."""
        return self._anchor[2]

    def wall(self) -> float:
        """Wall seconds (the clock's monotonic source) for deadlines and silences."""
        return self._monotonic()

    def __call__(self) -> float:
        wall, mission, rate = self._anchor
        return mission + (self._monotonic() - wall) * rate

    def pace(self, speedup: float) -> None:
        """Run at ``speedup`` mission seconds per wall second from now on."""
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        now = self._monotonic()
        wall, mission, rate = self._anchor
        self._anchor = (now, mission + (now - wall) * rate, float(speedup))

    def real_s(self, mission_s: float) -> float:
        """Wall seconds that ``mission_s`` of mission time take at the current pace."""
        return mission_s / self.speedup
