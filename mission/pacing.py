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

    A vehicle within ``tolerance`` of the ``nominal`` pace (the speed-up asked for) is
    taken to run at it: its samples arrive with a delivery delay that varies with the
    machine's load, and a clock left at its exact nominal pace is then better than one
    chasing that noise (the simulated PX4 runs on wall time × its speed-up exactly).
    Further off (a lockstep SITL falling behind, a speed-up meant for something else),
    the clock runs at the measured rate and closes its gap to the vehicle's time; the
    gap is measured on the least delayed sample of the window.

    Parameters
    ----------
    clock
        The mission clock to keep on the vehicle's time.
    nominal
        The pace asked for; ``None``: the clock's pace when the pacer is made.
    window_s
        Wall seconds over which the vehicle's rate is measured.
    catch_up_s
        Wall seconds in which a gap between mission and vehicle time is closed.
    every_s
        Wall seconds between re-pacings.
    tolerance
        Relative difference from ``nominal`` within which the vehicle counts as on pace.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        nominal: float | None = None,
        window_s: float = 5.0,
        catch_up_s: float = 2.0,
        every_s: float = 0.5,
        tolerance: float = 0.1,
    ) -> None:
        self.clock = clock
        self.nominal = float(nominal if nominal is not None else clock.speedup)
        self.window_s = window_s
        self.catch_up_s = catch_up_s
        self.every_s = every_s
        self.tolerance = tolerance
        #: (wall s, vehicle s, mission s when it arrived)
        self._samples: deque[tuple[float, float, float]] = deque()
        self._anchor: tuple[float, float] | None = None  # (vehicle s, mission s)
        self._last_paced: float | None = None

    def sample(self, wall_s: float, vehicle_s: float) -> float | None:
        """Take one sample (wall time now, the vehicle's time); the new pace when the
        clock was re-paced, else ``None``."""
        mission_s = self.clock()
        if self._samples and vehicle_s < self._samples[-1][1]:  # the vehicle rebooted
            self._samples.clear()
            self._anchor = None
        if self._anchor is None:
            self._anchor = (vehicle_s, mission_s)
            self._last_paced = wall_s
        self._samples.append((wall_s, vehicle_s, mission_s))
        while self._samples and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        assert self._last_paced is not None
        if wall_s - self._last_paced < self.every_s:
            return None
        (w0, v0, _), (w1, v1, _) = self._samples[0], self._samples[-1]
        if w1 - w0 < self.window_s / 2 or v1 <= v0:
            return None
        self._last_paced = wall_s
        rate = (v1 - v0) / (w1 - w0)
        av, am = self._anchor
        # the least delayed of the last second's samples (the gap changes as the
        # clock closes it, so older ones would overshoot)
        gap = max(am + (v - av) - m for w, v, m in self._samples if w >= wall_s - 1.0)
        on_pace = abs(rate / self.nominal - 1.0) <= self.tolerance
        base = self.nominal if on_pace else rate
        if on_pace and abs(gap) <= 0.5 * self.nominal:  # within half a wall second
            gap = 0.0
        pace = min(max(base + gap / self.catch_up_s, base / 2), base * 2)
        if abs(pace - self.clock.speedup) <= 0.005 * self.clock.speedup:
            return None
        self.clock.pace(pace)
        return pace

    async def follow(self, times: AsyncIterator[tuple[float, float]]) -> None:
        """Pace the clock from ``(wall s, vehicle s)`` samples until they end; each is
        timed on the clock's own wall time as it arrives (the link's stamp is the same
        on a normal event loop)."""
        async for _wall_s, vehicle_s in times:
            self.sample(self.clock.wall(), vehicle_s)
