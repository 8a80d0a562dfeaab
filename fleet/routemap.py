"""A route map of a plan (matplotlib, PNG): what goes where and what was left out.

Drawn in the site's ENU frame: the geofence (inclusion outline, exclusion zones
hatched), obstacles, each task's footprint coloured by its label (abstained ones
hatched), each robot's route through its viewpoints including the obstacle-avoiding
detours, the aerial sweep circles, robot starts, and the unserved tasks marked with a
cross and their reason.

Uses matplotlib's object API with the Agg canvas (no pyplot, no global state).
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Polygon as PolygonPatch
from shapely.geometry import Polygon

from coglance.errors import PlanningError
from coglance.fleet.routing import Plan
from coglance.fleet.tasks import RobotKind
from coglance.labels import PlatformLabel

__all__ = ["LABEL_COLOURS", "route_map_figure", "save_route_map"]

LABEL_COLOURS = {
    PlatformLabel.GROUND: "#b5651d",
    PlatformLabel.EITHER: "#2e8b57",
    PlatformLabel.BOTH: "#7b3fa0",
    None: "#d62728",  # abstained (or a request)
}
_ROUTE_COLOURS = {
    RobotKind.AERIAL: ["#1f77b4", "#17becf"],
    RobotKind.GROUND: ["#ff7f0e", "#8c564b"],
}


def _poly(ax, poly: Polygon, **kw) -> None:  # type: ignore[no-untyped-def]
    ax.add_patch(PolygonPatch(list(poly.exterior.coords), closed=True, **kw))


def route_map_figure(plan: Plan, *, title: str | None = None, size_in: float = 8.0) -> Figure:
    """The route map of ``plan`` as a matplotlib Figure (Agg canvas attached)."""
    problem = plan.problem
    fence = problem.site.fence
    fig = Figure(figsize=(size_in, size_in * 0.85))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for poly in fence.inclusion_polygons:
        _poly(ax, poly, fill=False, edgecolor="black", linewidth=1.5)
    for c in fence.inclusion_circles:
        ax.add_patch(
            CirclePatch((c.center_e_m, c.center_n_m), c.radius_m, fill=False, edgecolor="black")
        )
    for poly in fence.exclusion_polygons:
        _poly(ax, poly, facecolor="#f4cccc", edgecolor="#cc0000", hatch="xx", linewidth=1)
    for c in fence.exclusion_circles:
        ax.add_patch(
            CirclePatch(
                (c.center_e_m, c.center_n_m),
                c.radius_m,
                facecolor="#f4cccc",
                edgecolor="#cc0000",
                hatch="xx",
            )
        )
    for o in problem.site.obstacles:
        _poly(ax, o.polygon, facecolor="#9e9e9e", edgecolor="#555555", linewidth=0.8)
    seen_fp: set[str] = set()
    for t in problem.tasks:
        if t.reason in seen_fp:
            continue  # the two nodes of a ``both`` share one footprint
        seen_fp.add(t.reason)
        colour = LABEL_COLOURS.get(t.label, LABEL_COLOURS[None])
        _poly(
            ax,
            t.footprint,
            facecolor=colour,
            alpha=0.45,
            edgecolor=colour,
            hatch="//" if t.abstained else None,
        )
    kinds_seen = {RobotKind.AERIAL: 0, RobotKind.GROUND: 0}
    for route, robot in zip(plan.routes, problem.robots, strict=True):
        colours = _ROUTE_COLOURS[robot.kind]
        colour = colours[kinds_seen[robot.kind] % len(colours)]
        kinds_seen[robot.kind] += 1
        xs, ys = [robot.position_en[0]], [robot.position_en[1]]
        for stop in route.stops:
            for p in stop.approach_en:
                xs.append(p[0])
                ys.append(p[1])
            for vp in stop.viewpoints:
                xs.append(vp.e_m)
                ys.append(vp.n_m)
            if robot.kind is RobotKind.AERIAL and len(stop.viewpoints) > 1:
                visit = plan.visit(stop.task_id, robot.robot_id)
                if visit.sweep is not None:
                    ax.add_patch(
                        CirclePatch(
                            visit.sweep.center_en,
                            visit.sweep.radius_m,
                            fill=False,
                            linestyle=":",
                            edgecolor=colour,
                            linewidth=0.8,
                        )
                    )
        style = "-" if robot.kind is RobotKind.AERIAL else "--"
        ax.plot(
            xs,
            ys,
            style,
            color=colour,
            linewidth=1.4,
            label=f"{robot.robot_id} ({len(route.stops)} stops)",
        )
        ax.plot(xs[1:], ys[1:], ".", color=colour, markersize=3)
        ax.plot(
            *robot.position_en,
            marker="^" if robot.kind is RobotKind.AERIAL else "s",
            color=colour,
            markersize=9,
            markeredgecolor="black",
        )
    for u in plan.unserved:
        t = problem.task(u.task_id)
        ax.plot(*t.target_en, marker="x", color="#d62728", markersize=10, markeredgewidth=2)
        ax.annotate(
            f"{u.task_id}: {u.reason.value}",
            t.target_en,
            textcoords="offset points",
            xytext=(5, 5),
            fontsize=7,
            color="#d62728",
        )
    for label, colour in LABEL_COLOURS.items():
        name = "abstained / request" if label is None else label.value
        ax.plot([], [], "s", color=colour, alpha=0.6, label=name)
    if plan.unserved:
        ax.plot([], [], "x", color="#d62728", label=f"unserved ({len(plan.unserved)})")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    ax.set_title(
        title
        or (
            f"plan rev {plan.revision}: cost {plan.cost:.0f}, makespan {plan.makespan_s:.0f} s, "
            f"{len(plan.served)} served, {len(plan.unserved)} unserved"
        ),
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def save_route_map(
    plan: Plan, path: Path | str, *, title: str | None = None, dpi: int = 120
) -> Path:
    """Write the route map PNG to ``path`` (parent directories must exist).

    Raises
    ------
    PlanningError
        If the file cannot be written (the OS error is attached).
    """
    p = Path(path)
    fig = route_map_figure(plan, title=title)
    try:
        fig.savefig(p, dpi=dpi, format="png")
    except OSError as exc:
        raise PlanningError(f"{p}: cannot write the route map ({exc.strerror})") from exc
    return p
