"""The project's one exception tree.

Every error Co-GLANCE raises on purpose derives from :class:`CoGlanceError`, so a
caller (the CLI above all) can catch one type and print one line. Library errors
(pyproj, shapely, MAVSDK, httpx, onnxruntime …) are re-raised as one of these with
``raise … from exc`` so the original stays attached for debugging.

::

    CoGlanceError
    ├── MissionFileError        a mission, fence, obstacle or other input file is wrong
    ├── GeofenceViolation       a position, waypoint or segment breaks the geofence
    ├── PlanningError           the planner cannot build or solve a problem
    ├── CalibrationError        UQ inputs or calibration artifacts are unusable
    ├── PerceptionError         a model, frame or camera geometry is unusable
    ├── SimulationError         the simulated world was asked for something it cannot do
    └── LinkError               talking to a robot failed
        ├── UploadRejected      the vehicle/agent refused an upload (result attached)
        └── LinkTimeout         no answer within the time allowed

Messages say *what* is wrong, *where* (file, field, item, vehicle) and what would be
valid. Nothing in the project returns error strings instead of raising.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "CoGlanceError",
    "GeofenceViolation",
    "LinkError",
    "LinkTimeout",
    "MissionFileError",
    "PerceptionError",
    "PlanningError",
    "SimulationError",
    "UploadRejected",
]


class CoGlanceError(Exception):
    """Root of every error Co-GLANCE raises on purpose."""


class MissionFileError(CoGlanceError):
    """A mission directory or one of the files it references is invalid.

    Parameters
    ----------
    message
        What is wrong and what would be valid.
    path
        The file the problem is in, if known.
    field
        The field, key path (``robots[1].kind``) or feature index (``features[3]``).
    """

    def __init__(self, message: str, *, path: object = None, field: str | None = None) -> None:
        self.path = None if path is None else str(path)
        self.field = field
        self.detail = message
        where = ""
        if self.path is not None:
            where = self.path
        if field is not None:
            where = f"{where}: {field}" if where else field
        super().__init__(f"{where}: {message}" if where else message)


class GeofenceViolation(CoGlanceError):
    """A position, segment or mission item is outside the allowed volume."""


class PlanningError(CoGlanceError):
    """Tasks, routes or viewpoints could not be built from the given inputs."""


class CalibrationError(CoGlanceError):
    """Calibration data or a calibration artifact is unusable."""


class PerceptionError(CoGlanceError):
    """A model, frame or camera geometry is unusable."""


class SimulationError(CoGlanceError):
    """The simulated world, camera or robot was asked for something it cannot do."""


class LinkError(CoGlanceError):
    """Communication with a robot (drone or ground agent) failed."""


class UploadRejected(LinkError):
    """The vehicle or agent refused an upload.

    Parameters
    ----------
    message
        Human-readable explanation naming the item or field.
    result
        The peer's own result code or name (e.g. ``"UNSUPPORTED"``, HTTP 422).
    item_index
        Index of the offending item, if the peer said which one.
    """

    def __init__(
        self, message: str, *, result: object = None, item_index: int | None = None
    ) -> None:
        self.result = result
        self.item_index = item_index
        super().__init__(message)


class LinkTimeout(LinkError):
    """The peer did not answer within the time allowed."""
