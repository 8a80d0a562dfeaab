"""Time: the one clock the controller, the links' callers and the fakes share.

Mission time is wall time since the start times the speed-up (1 on real robots, the
simulation's factor otherwise). *Wall* time is the running asyncio event loop's own
``time()``: on a normal loop that is ``time.monotonic()``; on a loop with virtual time
it is virtual (no such loop is used yet). Outside a running loop it is
``time.monotonic()``. Against a vehicle the pace follows the vehicle's own clock
(:mod:`coglance.mission.pacing`).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "MissionClock", "loop_time"]


def loop_time() -> float:
    """The running event loop's time (seconds), else ``time.monotonic()``."""
    try:
        return asyncio.get_running_loop().time()
    except RuntimeError:
        return time.monotonic()


@runtime_checkable
class Clock(Protocol):
    """What keeps time for a run."""

    @property
    def speedup(self) -> float:
        """Mission seconds per wall second now."""
        ...

    def __call__(self) -> float:
        """Mission seconds since the start."""
        ...

    def wall(self) -> float:
        """Wall seconds (a monotonic origin) for deadlines and silences."""
        ...

    def real_s(self, mission_s: float) -> float:
        """Wall seconds that ``mission_s`` of mission time take."""
        ...

    def pace(self, speedup: float) -> None:
        """Run at ``speedup`` mission seconds per wall second from now on."""
        ...


class MissionClock:
    """Mission seconds: wall time since the start × the pace (see the module doc).

    The pace can change while the clock runs (:meth:`pace`): mission time stays
    continuous and only its rate changes, so the clock can follow a vehicle whose own
    clock runs slower than asked (a lockstep PX4 SITL that cannot keep up with its
    speed factor on a busy machine; :mod:`coglance.mission.pacing`).
    ``monotonic`` overrides the wall-time source (a fake for unit tests).
    """

    def __init__(
        self, speedup: float = 1.0, *, monotonic: Callable[[], float] | None = None
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self._monotonic = monotonic or loop_time
        self._t0 = self._monotonic()
        #: (wall, mission time) where the current pace took over, and the pace; one
        #: tuple, replaced whole, so another thread never reads a torn state
        self._anchor = (self._t0, 0.0, float(speedup))

    @property
    def speedup(self) -> float:
        """Mission seconds per wall second now."""
        return self._anchor[2]

    def wall(self) -> float:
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
