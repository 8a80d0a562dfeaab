"""A small table-driven state machine: states, triggers, named guards.

The controller's behaviour reads as a table (:data:`mission.controller.TRANSITIONS`):
each row says *from* which state a *trigger* leads *to* which state, and under which
named guard. Guards are plain predicates over a snapshot of the situation, so the
decisions are testable without sockets or clocks. The machine itself does no I/O;
whoever fires a trigger records the transition it returns.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from coglance.errors import CoGlanceError

__all__ = ["InvalidTransition", "Machine", "Transition"]

S = TypeVar("S", bound=enum.Enum)
T = TypeVar("T", bound=enum.Enum)


class InvalidTransition(CoGlanceError):
    """A trigger was fired that the table does not allow from the current state."""


@dataclass(frozen=True, kw_only=True)
class Transition(Generic[S, T]):
    """One row of the table. ``source=None`` means "from any non-final state"."""

    source: S | None
    trigger: T
    target: S
    guard: str | None = None


class Machine(Generic[S, T]):
    """Walks a transition table.

    Parameters
    ----------
    table
        The rows; the first row whose source, trigger and guard match wins.
    initial
        The start state.
    final
        States with no way out (``fire`` from them raises).
    guards
        Named predicates ``ctx -> bool`` referenced by the rows.
    """

    def __init__(
        self,
        table: Iterable[Transition[S, T]],
        *,
        initial: S,
        final: Iterable[S],
        guards: Mapping[str, Callable[[Any], bool]],
    ) -> None:
        self.table = tuple(table)
        self.final = frozenset(final)
        self.guards = dict(guards)
        missing = {r.guard for r in self.table if r.guard and r.guard not in self.guards}
        if missing:
            raise ValueError(f"transition table names unknown guards: {sorted(missing)}")
        self.state: S = initial
        self.history: list[tuple[S, T, S]] = []

    def allowed(self, ctx: Any = None) -> list[T]:
        """Triggers that would fire from the current state with this context."""
        return [r.trigger for r in self._rows() if self._guard_ok(r, ctx)]

    def fire(self, trigger: T, ctx: Any = None) -> tuple[S, S]:
        """Take the transition for ``trigger``; return ``(source, target)``.

        Raises
        ------
        InvalidTransition
            When no row (with a passing guard) allows it; the state is unchanged.
        """
        candidates = [r for r in self._rows() if r.trigger == trigger]
        for row in candidates:
            if self._guard_ok(row, ctx):
                source = self.state
                self.state = row.target
                self.history.append((source, trigger, row.target))
                return source, row.target
        failed = [r.guard for r in candidates if r.guard]
        why = f" (guard {', '.join(failed)} not met)" if failed else ""
        raise InvalidTransition(
            f"trigger {trigger.name} is not allowed in state {self.state.name}{why}; "
            f"allowed here: {', '.join(t.name for t in self.allowed(ctx)) or 'none'}"
        )

    @property
    def done(self) -> bool:
        return self.state in self.final

    def _rows(self) -> list[Transition[S, T]]:
        if self.state in self.final:
            return []
        return [r for r in self.table if r.source is None or r.source == self.state]

    def _guard_ok(self, row: Transition[S, T], ctx: Any) -> bool:
        return row.guard is None or bool(self.guards[row.guard](ctx))
