"""The mission clock kept on the vehicle's own clock.

A PX4 SITL in lockstep runs at most at its speed factor, and slower when the machine
cannot keep up (4.7x of 5 on two idle cores, 3.8x beside a loaded test run). Timeouts,
budgets and the simulated quadruped count mission time, so mission time must be the
vehicle's time, not wall time × the nominal factor. :class:`VehiclePacer` takes the
vehicle's boot time as it arrives (``ATTITUDE.time_boot_ms``) and re-paces a
:class:`~coglance.clock.MissionClock` so that mission time advances as the vehicle's
does: at the rate measured over the last few seconds, plus a correction that closes any
gap within ``catch_up_s``. A real vehicle runs at 1, and the pace stays 1.
"""

from __future__ import annotations

from collections import deque
from collections.abc import AsyncIterator

from coglance.clock import Clock

__all__ = ["VehiclePacer"]


class VehiclePacer:
    """Re-paces ``clock`` from samples of the vehicle's clock.

    Parameters
    ----------
    clock
        The mission clock to keep on the vehicle's time.
    window_s
        Wall seconds over which the vehicle's rate is measured.
    catch_up_s
        Wall seconds in which a gap between mission and vehicle time is closed.
    every_s
        Wall seconds between re-pacings.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        window_s: float = 3.0,
        catch_up_s: float = 2.0,
        every_s: float = 0.5,
    ) -> None:
        self.clock = clock
        self.window_s = window_s
        self.catch_up_s = catch_up_s
        self.every_s = every_s
        self._samples: deque[tuple[float, float]] = deque()
        self._anchor: tuple[float, float] | None = None  # (vehicle s, mission s)
        self._last_paced: float | None = None

    def sample(self, wall_s: float, vehicle_s: float) -> float | None:
        """Take one sample (wall time now, the vehicle's time); the new pace when the
        clock was re-paced, else ``None``."""
        if self._samples and vehicle_s < self._samples[-1][1]:  # the vehicle rebooted
            self._samples.clear()
            self._anchor = None
        if self._anchor is None:
            self._anchor = (vehicle_s, self.clock())
            self._last_paced = wall_s
        self._samples.append((wall_s, vehicle_s))
        while self._samples and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        assert self._last_paced is not None
        if wall_s - self._last_paced < self.every_s:
            return None
        (w0, v0), (w1, v1) = self._samples[0], self._samples[-1]
        if w1 - w0 < self.window_s / 2 or v1 <= v0:
            return None
        rate = (v1 - v0) / (w1 - w0)
        target = self._anchor[1] + (vehicle_s - self._anchor[0])
        pace = rate + (target - self.clock()) / self.catch_up_s
        pace = min(max(pace, rate / 2), rate * 2)
        self._last_paced = wall_s
        if abs(pace - self.clock.speedup) <= 0.005 * self.clock.speedup:
            return None
        self.clock.pace(pace)
        return pace

    async def follow(self, times: AsyncIterator[tuple[float, float]]) -> None:
        """Pace the clock from ``(wall s, vehicle s)`` samples until they end; each is
        timed on the clock's own wall time as it arrives (the link's stamp is the same
        on a normal event loop, and only the clock's is right under virtual time)."""
        async for _wall_s, vehicle_s in times:
            self.sample(self.clock.wall(), vehicle_s)
