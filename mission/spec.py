"""Mission files: ``MISSION_DIR/mission.toml`` and the files it references.

A mission directory holds ``mission.toml`` plus the geofence (QGroundControl ``.plan``
or GeoJSON) and obstacle (GeoJSON) files it names by relative path. Loading goes
text → plain data (tomllib) → validated frozen objects; nothing is evaluated.

Every problem is a :class:`~coglance.errors.MissionFileError` naming the file, the
key path (``robots[1].kind``) and what would be valid. Unknown keys are errors too,
so a typo never silently falls back to a default.

The file format, with every key, is documented in the README ("Mission files").
"""

from __future__ import annotations

import enum
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coglance.errors import MissionFileError
from coglance.fleet.geo import Geofence, LocalFrame, Obstacles
from coglance.fleet.geofiles import load_geofence, load_obstacles
from coglance.world import Scenario, WorldSpec

__all__ = [
    "MISSION_FILE",
    "AerialRobotSpec",
    "GroundRobotSpec",
    "MissionSpec",
    "ModelSpec",
    "RobotKind",
    "RobotSpec",
    "Scenario",
    "UqLevels",
    "UqSpec",
    "WorldSpec",
    "load_mission",
]

MISSION_FILE = "mission.toml"

#: Link URL schemes MAVSDK understands for the drone, and HTTP for the ground agent.
AERIAL_SCHEMES = ("udp", "udpin", "udpout", "tcp", "tcpin", "tcpout", "serial")
GROUND_SCHEMES = ("http", "https")
#: The link value that selects the embedded simulated robot.
SIM_LINK = "sim"


class RobotKind(enum.Enum):
    AERIAL = "aerial"
    GROUND = "ground"


@dataclass(frozen=True, kw_only=True)
class RobotSpec:
    """What every robot has.

    ``start_e_m``/``start_n_m`` are the start in the site's ENU frame, derived from
    ``start_lat_deg``/``start_lon_deg``.
    """

    robot_id: str
    kind: RobotKind
    link: str
    start_lat_deg: float
    start_lon_deg: float
    start_e_m: float
    start_n_m: float
    cruise_speed_m_s: float

    @property
    def is_simulated(self) -> bool:
        """Whether the link selects the embedded simulated robot."""
        return self.link == SIM_LINK

    @property
    def start_en(self) -> tuple[float, float]:
        return (self.start_e_m, self.start_n_m)


@dataclass(frozen=True, kw_only=True)
class AerialRobotSpec(RobotSpec):
    """A PX4 multicopter with a camera."""

    survey_alt_m: float
    sweep_alt_m: float
    camera_pitch_deg: float
    sweep_radius_m: float | None
    sweep_points: int
    hold_s: float
    acceptance_radius_m: float
    endurance_s: float | None


@dataclass(frozen=True, kw_only=True)
class GroundRobotSpec(RobotSpec):
    """A quadruped with a camera on its body."""

    standoff_m: float
    body_radius_m: float
    camera_height_m: float
    hold_s: float


@dataclass(frozen=True, kw_only=True)
class UqLevels:
    """Risk and coverage levels for one prediction task (paper §UQ).

    ``alpha``: risk tolerance of the certified singletons; ``delta``: the probability
    over calibration that the guarantee fails; ``epsilon``: miscoverage of the
    conformal sets; ``artifact``: the calibration artifact JSON, or ``None`` for the
    shipped default.
    """

    alpha: float
    delta: float
    epsilon: float
    artifact: Path | None


@dataclass(frozen=True, kw_only=True)
class UqSpec:
    allocation: UqLevels
    detection: UqLevels


@dataclass(frozen=True, kw_only=True)
class ModelSpec:
    """Model files (ONNX); ``None`` selects the weights shipped with the package."""

    occlusion: Path | None
    detector: Path | None


@dataclass(frozen=True, kw_only=True)
class MissionSpec:
    """A validated mission.

    Positions are in ``frame`` (ENU metres around the site origin); altitudes of the
    fence are relative to the origin (home).
    """

    name: str
    directory: Path
    frame: LocalFrame
    geofence: Geofence
    geofence_path: Path
    obstacles: Obstacles
    obstacles_path: Path | None
    robots: tuple[RobotSpec, ...]
    uq: UqSpec
    models: ModelSpec
    world: WorldSpec

    def robots_of(self, kind: RobotKind) -> tuple[RobotSpec, ...]:
        return tuple(r for r in self.robots if r.kind is kind)

    @property
    def aerial(self) -> tuple[AerialRobotSpec, ...]:
        return tuple(r for r in self.robots if isinstance(r, AerialRobotSpec))

    @property
    def ground(self) -> tuple[GroundRobotSpec, ...]:
        return tuple(r for r in self.robots if isinstance(r, GroundRobotSpec))

    def robot(self, robot_id: str) -> RobotSpec:
        for r in self.robots:
            if r.robot_id == robot_id:
                return r
        raise KeyError(robot_id)


# ---------------------------------------------------------------------------------
# reading


_MISSING = object()


class _Table:
    """A TOML table being read: typed getters that name the key path in errors,
    and a final check that no unknown key is left."""

    def __init__(self, data: Any, *, path: Path, where: str) -> None:
        if not isinstance(data, dict):
            raise MissionFileError(
                f"expected a table, found {type(data).__name__}", path=path, field=where or None
            )
        self.data = data
        self.path = path
        self.where = where
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def error(self, name: str, message: str) -> MissionFileError:
        return MissionFileError(message, path=self.path, field=self.key(name))

    def get(
        self,
        name: str,
        kind: str,
        default: Any = _MISSING,
        check: Callable[[Any], bool] | None = None,
        rule: str = "",
    ) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is _MISSING:
                raise self.error(name, f"missing required key ({kind})")
            return default
        v = self.data[name]
        if kind == "number":
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise self.error(name, f"expected a finite number, found {v!r}")
            v = float(v)
        elif kind == "integer":
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.error(name, f"expected an integer, found {v!r}")
        elif kind == "string":
            if not isinstance(v, str) or not v.strip():
                raise self.error(name, f"expected a non-empty string, found {v!r}")
        elif kind == "table":
            return _Table(v, path=self.path, where=self.key(name))
        elif kind == "array of tables":
            if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
                raise self.error(name, "expected an array of tables ([[" + name + "]])")
            return [
                _Table(x, path=self.path, where=f"{self.key(name)}[{i}]") for i, x in enumerate(v)
            ]
        if check is not None and not check(v):
            raise self.error(name, f"{v!r} is not allowed; {rule}")
        return v

    def table(self, name: str, *, required: bool = True) -> _Table:
        if not required and name not in self.data:
            self.used.add(name)
            return _Table({}, path=self.path, where=self.key(name))
        return self.get(name, "table")

    def enum(self, name: str, enum_cls: type[enum.Enum], default: Any = _MISSING) -> Any:
        allowed = ", ".join(repr(e.value) for e in enum_cls)
        raw = self.get(name, "string", default=_MISSING if default is _MISSING else default.value)
        try:
            return enum_cls(raw)
        except ValueError:
            raise self.error(name, f"unknown value {raw!r}; expected one of {allowed}") from None

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            allowed = ", ".join(sorted(self.used))
            raise MissionFileError(
                f"unknown key(s) {', '.join(map(repr, extra))}; allowed here: {allowed}",
                path=self.path,
                field=self.where or None,
            )


def _positive(v: float) -> bool:
    return v > 0


def _unit_open(v: float) -> bool:
    return 0.0 < v < 1.0


def _file(t: _Table, directory: Path, name: str, *, required: bool) -> Path | None:
    raw = t.get(name, "string", default=_MISSING if required else None)
    if raw is None:
        return None
    p = (directory / raw).resolve()
    if not p.is_file():
        raise t.error(name, f"referenced file {raw!r} does not exist (looked for {p})")
    return p


def _link(t: _Table, kind: RobotKind) -> str:
    link = t.get("link", "string", default=SIM_LINK)
    if link == SIM_LINK:
        return link
    schemes = AERIAL_SCHEMES if kind is RobotKind.AERIAL else GROUND_SCHEMES
    scheme = link.split("://", 1)[0] if "://" in link else ""
    if scheme not in schemes:
        raise t.error(
            "link",
            f"{link!r} is not a {kind.value} link URL; use {SIM_LINK!r} for the simulated robot "
            f"or a URL with scheme {', '.join(s + '://' for s in schemes)}",
        )
    return link


def _robot(t: _Table, frame: LocalFrame, fence: Geofence) -> RobotSpec:
    robot_id = t.get("id", "string")
    kind = t.enum("kind", RobotKind)
    start = t.table("start")
    lat = start.get(
        "lat_deg", "number", check=lambda v: -90 <= v <= 90, rule="latitudes lie in [-90, 90]"
    )
    lon = start.get(
        "lon_deg", "number", check=lambda v: -180 <= v <= 180, rule="longitudes lie in [-180, 180]"
    )
    start.done()
    e, n = frame.to_en(lat, lon)
    if not fence.contains((e, n)):
        d = -fence.distance_to_boundary((e, n))
        raise t.error(
            "start",
            f"robot {robot_id!r} starts at lat {lat}, lon {lon}, which is {d:.1f} m outside the "
            "geofence; every robot must start inside it",
        )
    common: dict[str, Any] = dict(
        robot_id=robot_id,
        kind=kind,
        link=_link(t, kind),
        start_lat_deg=lat,
        start_lon_deg=lon,
        start_e_m=e,
        start_n_m=n,
    )
    pos = dict(check=_positive, rule="must be > 0")
    if kind is RobotKind.AERIAL:
        spec: RobotSpec = AerialRobotSpec(
            **common,
            cruise_speed_m_s=t.get("cruise_speed_m_s", "number", 5.0, **pos),
            survey_alt_m=t.get("survey_alt_m", "number", 10.0, **pos),
            sweep_alt_m=t.get("sweep_alt_m", "number", 10.0, **pos),
            camera_pitch_deg=t.get(
                "camera_pitch_deg",
                "number",
                -45.0,
                check=lambda v: -90 <= v <= 0,
                rule="pitch is in [-90, 0] degrees (negative = down)",
            ),
            sweep_radius_m=t.get("sweep_radius_m", "number", None, **pos),
            sweep_points=t.get(
                "sweep_points", "integer", 8, check=lambda v: 3 <= v <= 64, rule="must be in 3..64"
            ),
            hold_s=t.get("hold_s", "number", 1.0, check=lambda v: v >= 0, rule="must be >= 0"),
            acceptance_radius_m=t.get("acceptance_radius_m", "number", 1.0, **pos),
            endurance_s=t.get("endurance_s", "number", 1200.0, **pos),
        )
        if fence.max_alt_m is not None:
            for key in ("survey_alt_m", "sweep_alt_m"):
                alt = getattr(spec, key)
                if alt > fence.max_alt_m:
                    raise t.error(
                        key,
                        f"{alt} m is above the geofence ceiling max_alt_m = {fence.max_alt_m} m",
                    )
    else:
        spec = GroundRobotSpec(
            **common,
            cruise_speed_m_s=t.get("cruise_speed_m_s", "number", 1.2, **pos),
            standoff_m=t.get("standoff_m", "number", 2.0, **pos),
            body_radius_m=t.get("body_radius_m", "number", 0.5, **pos),
            camera_height_m=t.get("camera_height_m", "number", 0.5, **pos),
            hold_s=t.get("hold_s", "number", 2.0, check=lambda v: v >= 0, rule="must be >= 0"),
        )
    t.done()
    return spec


def _uq_levels(t: _Table, directory: Path, alpha: float) -> UqLevels:
    rule = "must be strictly between 0 and 1"
    a = t.get("alpha", "number", alpha, check=_unit_open, rule=rule)
    levels = UqLevels(
        alpha=a,
        delta=t.get("delta", "number", 0.1, check=_unit_open, rule=rule),
        epsilon=t.get("epsilon", "number", a, check=_unit_open, rule=rule),
        artifact=_file(t, directory, "artifact", required=False),
    )
    t.done()
    return levels


def load_mission(mission_dir: Path) -> MissionSpec:
    """Load and validate ``mission_dir/mission.toml`` and every file it references.

    Raises
    ------
    MissionFileError
        For any problem, naming the file and key.
    """
    directory = Path(mission_dir)
    path = directory / MISSION_FILE
    if not directory.is_dir():
        raise MissionFileError("not a directory; pass a mission directory", path=directory)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise MissionFileError(
            f"no {MISSION_FILE} here; a mission directory holds {MISSION_FILE} and the files "
            "it references",
            path=directory,
        ) from exc
    except tomllib.TOMLDecodeError as exc:
        raise MissionFileError(f"TOML syntax error: {exc}", path=path) from exc
    except UnicodeDecodeError as exc:
        raise MissionFileError("not UTF-8 text", path=path) from exc

    root = _Table(raw, path=path, where="")
    meta = root.table("mission")
    name = meta.get("name", "string")
    meta.done()

    site = root.table("site")
    frame = LocalFrame(
        origin_lat_deg=site.get(
            "origin_lat_deg",
            "number",
            check=lambda v: -90 <= v <= 90,
            rule="latitudes lie in [-90, 90]",
        ),
        origin_lon_deg=site.get(
            "origin_lon_deg",
            "number",
            check=lambda v: -180 <= v <= 180,
            rule="longitudes lie in [-180, 180]",
        ),
        origin_alt_m=site.get("origin_alt_m", "number", 0.0),
    )
    fence_path = _file(site, directory, "geofence", required=True)
    assert fence_path is not None
    obstacles_path = _file(site, directory, "obstacles", required=False)
    min_alt = site.get("min_alt_m", "number", None)
    max_alt = site.get("max_alt_m", "number", None, check=_positive, rule="must be > 0")
    if min_alt is not None and max_alt is not None and min_alt >= max_alt:
        raise site.error("min_alt_m", f"{min_alt} must be below max_alt_m = {max_alt}")
    site.done()

    fence = load_geofence(fence_path, frame)
    fence = Geofence(
        inclusion_polygons=fence.inclusion_polygons,
        inclusion_circles=fence.inclusion_circles,
        exclusion_polygons=fence.exclusion_polygons,
        exclusion_circles=fence.exclusion_circles,
        min_alt_m=min_alt,
        max_alt_m=max_alt,
    )
    obstacles = load_obstacles(obstacles_path, frame) if obstacles_path else Obstacles()

    robots_t = root.get("robots", "array of tables")
    if not robots_t:
        raise root.error("robots", "at least one [[robots]] entry is required")
    robots = tuple(_robot(t, frame, fence) for t in robots_t)
    ids = [r.robot_id for r in robots]
    for i, rid in enumerate(ids):
        if rid in ids[:i]:
            raise MissionFileError(
                f"duplicate robot id {rid!r}; robot ids must be unique",
                path=path,
                field=f"robots[{i}].id",
            )

    uq_t = root.table("uq", required=False)
    uq = UqSpec(
        allocation=_uq_levels(uq_t.table("allocation", required=False), directory, 0.15),
        detection=_uq_levels(uq_t.table("detection", required=False), directory, 0.20),
    )
    uq_t.done()

    models_t = root.table("models", required=False)
    models = ModelSpec(
        occlusion=_file(models_t, directory, "occlusion", required=False),
        detector=_file(models_t, directory, "detector", required=False),
    )
    models_t.done()

    world_t = root.table("world", required=False)
    world = WorldSpec(
        scenario=world_t.enum("scenario", Scenario, Scenario.CONSTRUCTION),
        seed=world_t.get(
            "seed", "integer", 0, check=lambda v: 0 <= v < 2**32, rule="must be in 0..2**32-1"
        ),
        density=world_t.get(
            "density", "number", 1.0, check=lambda v: 0 < v <= 4, rule="must be in (0, 4]"
        ),
        people_per_ha=world_t.get(
            "people_per_ha",
            "number",
            None,
            check=lambda v: 0 <= v <= 200,
            rule="must be in [0, 200]",
        ),
    )
    world_t.done()
    root.done()

    return MissionSpec(
        name=name,
        directory=directory.resolve(),
        frame=frame,
        geofence=fence,
        geofence_path=fence_path,
        obstacles=obstacles,
        obstacles_path=obstacles_path,
        robots=robots,
        uq=uq,
        models=models,
        world=world,
    )
