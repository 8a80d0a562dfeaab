"""How to search: solver choice, seed and stopping criteria (a checked value object).

Nothing here reads a clock: a time limit is a number handed to the solver, and for a
reproducible plan (same input + same seed → same plan) give a ``solution_limit`` and
no ``time_limit_s``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from coglance.errors import PlanningError

__all__ = ["FirstSolution", "Metaheuristic", "SolveParams", "Solver"]


class Solver(enum.Enum):
    """Which search backs :func:`fleet.routing.solve`.

    ``ORTOOLS``: OR-Tools routing (the paper's solver); every feature.
    ``PYVRP``: PyVRP's iterated local search; no makespan term.
    ``EXACT``: Held-Karp over every assignment; ≤ 12 tasks, no budgets or makespan.
    """

    ORTOOLS = "ortools"
    PYVRP = "pyvrp"
    EXACT = "exact"


class FirstSolution(enum.Enum):
    """OR-Tools first-solution strategies worth choosing here."""

    SAVINGS = "SAVINGS"
    PATH_CHEAPEST_ARC = "PATH_CHEAPEST_ARC"
    PARALLEL_CHEAPEST_INSERTION = "PARALLEL_CHEAPEST_INSERTION"
    LOCAL_CHEAPEST_INSERTION = "LOCAL_CHEAPEST_INSERTION"
    GLOBAL_CHEAPEST_ARC = "GLOBAL_CHEAPEST_ARC"
    CHRISTOFIDES = "CHRISTOFIDES"


class Metaheuristic(enum.Enum):
    """OR-Tools local-search metaheuristics; ``GREEDY_DESCENT`` stops at a local optimum."""

    GUIDED_LOCAL_SEARCH = "GUIDED_LOCAL_SEARCH"
    GREEDY_DESCENT = "GREEDY_DESCENT"
    SIMULATED_ANNEALING = "SIMULATED_ANNEALING"
    TABU_SEARCH = "TABU_SEARCH"


@dataclass(frozen=True, kw_only=True)
class SolveParams:
    """Search parameters.

    Parameters
    ----------
    solver
        The backend.
    seed
        Seeds the search: PyVRP's generator; OR-Tools' solver RNG (``ReSeed``), which
        its default operators do not draw on, so OR-Tools plans do not vary with it.
    time_limit_s
        Wall-clock limit of the search, seconds; ``None``: none.
    solution_limit
        OR-Tools: solutions examined; PyVRP: iterations. ``None``: none.
    first_solution_only
        Stop at the first solution (OR-Tools: the construction heuristic, no local
        search; PyVRP: one iteration).
    first_solution
        OR-Tools construction heuristic (SAVINGS gets GLS closest at N = 200).
    metaheuristic
        OR-Tools improvement phase.
    warm_start
        Re-planning: start the search from the previous routes.
    polish
        Finish with 2-opt/Or-opt inside each route (:mod:`fleet.routing_polish`);
        not applied with ``first_solution_only`` or by the exact backend.

    Raises
    ------
    PlanningError
        For a search that would never stop (no limit and a metaheuristic that does
        not stop by itself) or non-positive limits.
    """

    solver: Solver = Solver.ORTOOLS
    seed: int = 0
    time_limit_s: float | None = 1.0
    solution_limit: int | None = None
    first_solution_only: bool = False
    first_solution: FirstSolution = FirstSolution.SAVINGS
    metaheuristic: Metaheuristic = Metaheuristic.GUIDED_LOCAL_SEARCH
    warm_start: bool = True
    polish: bool = True

    def __post_init__(self) -> None:
        for name, enum_cls in (
            ("solver", Solver),
            ("first_solution", FirstSolution),
            ("metaheuristic", Metaheuristic),
        ):
            if not isinstance(getattr(self, name), enum_cls):
                raise PlanningError(f"SolveParams.{name} must be a {enum_cls.__name__}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise PlanningError(f"SolveParams.seed must be an int >= 0, got {self.seed!r}")
        if self.time_limit_s is not None and not (
            math.isfinite(self.time_limit_s) and self.time_limit_s > 0
        ):
            raise PlanningError(f"time_limit_s must be > 0 or None, got {self.time_limit_s}")
        if self.solution_limit is not None and (
            not isinstance(self.solution_limit, int) or self.solution_limit < 1
        ):
            raise PlanningError(f"solution_limit must be an int >= 1, got {self.solution_limit}")
        stops_itself = (
            self.first_solution_only
            or self.solver is Solver.EXACT
            or (
                self.solver is Solver.ORTOOLS and self.metaheuristic is Metaheuristic.GREEDY_DESCENT
            )
        )
        if not stops_itself and self.time_limit_s is None and self.solution_limit is None:
            raise PlanningError(
                f"{self.solver.value} with {self.metaheuristic.value} never stops on its own: "
                "give time_limit_s or solution_limit (or first_solution_only=True)"
            )

    @property
    def deterministic(self) -> bool:
        """Whether the result depends only on the input and the seed (no time limit)."""
        return self.time_limit_s is None
