"""What perception consumes and produces: frames, camera geometry, predictions.

Pixel coordinates everywhere in :mod:`perception` are *continuous* image coordinates:
``u`` grows to the right, ``v`` grows downwards, the top-left corner of the image is
``(0, 0)`` and the centre of the pixel in column ``c``, row ``r`` is ``(c + 0.5, r + 0.5)``.
A box ``(x0, y0, x1, y1)`` that covers columns ``c0 … c1`` and rows ``r0 … r1``
(inclusive) is ``(c0, r0, c1 + 1, r1 + 1)``. Masks are boolean arrays indexed
``mask[row, col]``.

ENU is the mission's local east-north-up frame in metres (:class:`fleet.geo.LocalFrame`);
the ground is the plane ``up = 0`` unless a caller says otherwise.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from coglance.errors import PerceptionError
from coglance.labels import PLATFORM_LABELS, PlatformLabel

__all__ = [
    "CameraIntrinsics",
    "CameraPose",
    "Detection",
    "Frame",
    "OcclusionPrediction",
    "PixelBox",
    "View",
]

# A softmax row may be off by float rounding (float32 model outputs); more is a bug.
_PROB_SUM_TOL = 1e-3


class View(enum.Enum):
    """Where a frame was taken from: the drone's camera or the ground robot's."""

    AERIAL = "aerial"
    GROUND = "ground"


def _finite(owner: str, name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PerceptionError(f"{owner}.{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True, kw_only=True)
class CameraIntrinsics:
    """A pinhole camera without distortion (undistort images before using it).

    Parameters
    ----------
    fx_px, fy_px
        Focal lengths in pixels (> 0).
    cx_px, cy_px
        Principal point in continuous pixel coordinates (``u`` right, ``v`` down,
        pixel centres at integer + 0.5): a centred principal point of a 320×240 image
        is ``(160.0, 120.0)``.
    width_px, height_px
        Image size the intrinsics belong to.
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        for name in ("fx_px", "fy_px", "cx_px", "cy_px"):
            object.__setattr__(self, name, _finite("intrinsics", name, getattr(self, name)))
        if self.fx_px <= 0 or self.fy_px <= 0:
            raise PerceptionError(
                f"intrinsics focal lengths must be > 0 px, got fx={self.fx_px}, fy={self.fy_px}"
            )
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise PerceptionError(f"intrinsics.{name} must be a positive integer, got {v!r}")

    @classmethod
    def from_fov(cls, *, width_px: int, height_px: int, hfov_deg: float) -> CameraIntrinsics:
        """Square pixels, centred principal point, horizontal field of view in degrees."""
        if not 0.0 < hfov_deg < 180.0:
            raise PerceptionError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        f = 0.5 * width_px / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(
            fx_px=f,
            fy_px=f,
            cx_px=width_px / 2.0,
            cy_px=height_px / 2.0,
            width_px=width_px,
            height_px=height_px,
        )

    def matrix(self) -> np.ndarray:
        """The 3×3 camera matrix ``K`` (OpenCV convention, continuous coordinates)."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def scaled(self, width_px: int, height_px: int) -> CameraIntrinsics:
        """The same camera for an image resized to ``width_px × height_px``."""
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        return CameraIntrinsics(
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=self.cx_px * sx,
            cy_px=self.cy_px * sy,
            width_px=width_px,
            height_px=height_px,
        )


@dataclass(frozen=True, kw_only=True)
class CameraPose:
    """Where the camera is and where it looks, in the mission's ENU frame.

    Parameters
    ----------
    east_m, north_m, up_m
        Position of the camera's optical centre, ENU metres; ``up_m`` is the height
        above the ground plane ``up = 0`` (for the drone: altitude above home plus the
        gimbal offset; for the ground robot: its camera height).
    yaw_deg
        Compass heading of the optical axis: 0 = north, 90 = east (clockwise seen from
        above).
    pitch_deg
        Elevation of the optical axis above the horizontal: 0 = level, negative =
        looking down (−90 = straight down), in ``[-90, 90]``. For a drone this is the
        gimbal pitch plus the body pitch.
    roll_deg
        Rotation about the optical axis; positive turns the image's right side down
        (aerospace "right wing down"), i.e. scene content rotates counter-clockwise
        in the image.
    """

    east_m: float
    north_m: float
    up_m: float
    yaw_deg: float
    pitch_deg: float
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("east_m", "north_m", "up_m", "yaw_deg", "pitch_deg", "roll_deg"):
            object.__setattr__(self, name, _finite("pose", name, getattr(self, name)))
        if not -90.0 <= self.pitch_deg <= 90.0:
            raise PerceptionError(f"pose.pitch_deg must be in [-90, 90], got {self.pitch_deg}")

    @property
    def position_enu_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])


@dataclass(frozen=True, kw_only=True)
class Frame:
    """One camera image with the geometry it was taken with.

    Parameters
    ----------
    image_bgr
        ``(H, W, 3)`` uint8 image, OpenCV's BGR channel order.
    time_s
        Capture time, seconds (any monotonic clock the caller uses).
    view
        Aerial or ground; ``None`` if unknown.
    pose, intrinsics
        Camera pose and intrinsics; ``None`` when unknown (then nothing is
        georeferenced). Intrinsics describe the image as given (same size).
    frame_id
        Optional identifier (file stem, sequence number) carried into events.
    """

    image_bgr: np.ndarray = field(repr=False)
    time_s: float = 0.0
    view: View | None = None
    pose: CameraPose | None = None
    intrinsics: CameraIntrinsics | None = None
    frame_id: str | None = None

    def __post_init__(self) -> None:
        img = self.image_bgr
        if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3:
            shape = getattr(img, "shape", None)
            raise PerceptionError(f"frame image must be an (H, W, 3) array, got shape {shape}")
        if img.dtype != np.uint8:
            raise PerceptionError(f"frame image must be uint8, got {img.dtype}")
        _finite("frame", "time_s", self.time_s)
        intr = self.intrinsics
        if intr is not None and (intr.width_px, intr.height_px) != (img.shape[1], img.shape[0]):
            raise PerceptionError(
                f"frame intrinsics are for {intr.width_px}x{intr.height_px} px but the image is "
                f"{img.shape[1]}x{img.shape[0]}; use CameraIntrinsics.scaled()"
            )

    @property
    def width_px(self) -> int:
        return int(self.image_bgr.shape[1])

    @property
    def height_px(self) -> int:
        return int(self.image_bgr.shape[0])


@dataclass(frozen=True, kw_only=True)
class PixelBox:
    """An axis-aligned box in continuous pixel coordinates (see the module docstring)."""

    x0_px: float
    y0_px: float
    x1_px: float
    y1_px: float

    def __post_init__(self) -> None:
        for name in ("x0_px", "y0_px", "x1_px", "y1_px"):
            object.__setattr__(self, name, _finite("box", name, getattr(self, name)))
        if self.x1_px < self.x0_px or self.y1_px < self.y0_px:
            raise PerceptionError(f"box corners are out of order: {self.as_tuple()}")

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x0_px, self.y0_px, self.x1_px, self.y1_px)

    @property
    def width_px(self) -> float:
        return self.x1_px - self.x0_px

    @property
    def height_px(self) -> float:
        return self.y1_px - self.y0_px

    @property
    def bottom_centre_px(self) -> tuple[float, float]:
        """Where a standing object touches the ground: middle of the bottom edge."""
        return ((self.x0_px + self.x1_px) / 2.0, self.y1_px)


def _check_probs(owner: str, probs: np.ndarray, k: int) -> np.ndarray:
    p = np.asarray(probs, dtype=np.float64)
    if p.shape != (k,):
        raise PerceptionError(f"{owner} probs must have shape ({k},), got {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0) or abs(float(p.sum()) - 1.0) > _PROB_SUM_TOL:
        raise PerceptionError(f"{owner} probs must be a probability vector, got {p.tolist()}")
    p = p / p.sum()
    p.setflags(write=False)
    return p


def _check_confidence(owner: str, confidence: float) -> float:
    c = _finite(owner, "confidence", confidence)
    if not 0.0 <= c <= 1.0:
        raise PerceptionError(f"{owner}.confidence must be in [0, 1], got {c}")
    return c


@dataclass(frozen=True, kw_only=True, eq=False)
class OcclusionPrediction:
    """One occlusion the model found in a frame.

    Parameters
    ----------
    mask
        ``(H, W)`` bool, the frame's size: the occluder's pixels.
    box
        The mask's bounding box (continuous pixel coordinates).
    probs
        ``(3,)`` softmax over the platform labels in :data:`coglance.labels.PLATFORM_LABELS`
        order (ground, either, both).
    confidence
        The model's score that this is an occlusion at all, ``[0, 1]``.
    footprint_enu
        The ground area the mask covers, ENU metres (shapely polygon), when the frame
        had a pose and intrinsics; else ``None``.
    """

    mask: np.ndarray = field(repr=False)
    box: PixelBox
    probs: np.ndarray
    confidence: float
    footprint_enu: Polygon | MultiPolygon | None = None

    def __post_init__(self) -> None:
        m = np.asarray(self.mask)
        if m.ndim != 2:
            raise PerceptionError(f"occlusion mask must be 2-D, got shape {m.shape}")
        m = m.astype(bool, copy=False)
        m.setflags(write=False)
        object.__setattr__(self, "mask", m)
        object.__setattr__(self, "probs", _check_probs("occlusion", self.probs, 3))
        object.__setattr__(self, "confidence", _check_confidence("occlusion", self.confidence))

    @property
    def label(self) -> PlatformLabel:
        """The most probable platform label."""
        return PLATFORM_LABELS[int(np.argmax(self.probs))]

    @property
    def label_prob(self) -> float:
        """Max softmax: the confidence the UQ stage thresholds."""
        return float(np.max(self.probs))

    @property
    def area_px(self) -> int:
        return int(self.mask.sum())


@dataclass(frozen=True, kw_only=True, eq=False)
class Detection:
    """One object the detector found (a person or a person-sized distractor).

    Parameters
    ----------
    box
        Continuous pixel coordinates in the frame.
    probs
        ``(K,)`` softmax over ``class_names``.
    class_names
        The detector's classes in index order (from its training data), e.g.
        ``("person", "post", "bag", "crate")``.
    confidence
        The model's score that there is an object here at all, ``[0, 1]``.
    ground_point_enu
        ``(east_m, north_m)`` where the box's bottom centre meets the ground, when the
        frame had a pose and intrinsics; else ``None``.
    ground_m_per_px
        How many metres that ground point moves per pixel the box's bottom edge is off
        (:func:`perception.georef.ground_metres_per_pixel`; ``inf`` at the horizon), set
        with ``ground_point_enu``; ``None`` when unknown (e.g. ground truth).
    """

    box: PixelBox
    probs: np.ndarray
    class_names: tuple[str, ...]
    confidence: float
    ground_point_enu: tuple[float, float] | None = None
    ground_m_per_px: float | None = None

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.class_names)
        if not names or len(set(names)) != len(names):
            raise PerceptionError(f"detection class_names must be distinct, got {names}")
        object.__setattr__(self, "class_names", names)
        object.__setattr__(self, "probs", _check_probs("detection", self.probs, len(names)))
        object.__setattr__(self, "confidence", _check_confidence("detection", self.confidence))
        if self.ground_point_enu is not None:
            e, n = self.ground_point_enu
            object.__setattr__(
                self,
                "ground_point_enu",
                (_finite("detection", "east_m", e), _finite("detection", "north_m", n)),
            )
        if self.ground_m_per_px is not None and not float(self.ground_m_per_px) >= 0.0:
            raise PerceptionError(
                f"detection ground_m_per_px must be >= 0 (or inf), got {self.ground_m_per_px}"
            )

    @property
    def label(self) -> str:
        """The most probable class name."""
        return self.class_names[int(np.argmax(self.probs))]

    @property
    def label_prob(self) -> float:
        return float(np.max(self.probs))

    def prob_of(self, name: str) -> float:
        """Probability of one class by name (e.g. ``"person"``)."""
        try:
            return float(self.probs[self.class_names.index(name)])
        except ValueError:
            raise PerceptionError(
                f"detector has no class {name!r}; its classes are {list(self.class_names)}"
            ) from None
