"""Mission time (re-exported from :mod:`coglance.clock`, where the one clock lives)."""

from __future__ import annotations

from coglance.clock import Clock, MissionClock, loop_time

__all__ = ["Clock", "MissionClock", "loop_time"]
