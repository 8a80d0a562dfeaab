"""Pinhole camera models in the mission's ENU frame: intrinsics, pose, projection.

Conventions (the same as :mod:`perception`'s, so frames pass between them unchanged):

* ENU is the site's local east-north-up frame in metres (:class:`fleet.geo.LocalFrame`);
  the ground is the plane ``up = 0``.
* Pixel coordinates are *continuous*: ``u`` grows to the right, ``v`` downwards, the
  image's top-left corner is ``(0, 0)`` and the centre of the pixel in column ``c``,
  row ``r`` is ``(c + 0.5, r + 0.5)``. A point projecting to ``(u, v)`` lies in pixel
  ``(floor(u), floor(v))``.
* A pose's ``yaw_deg`` is the compass heading of the optical axis (0 = north, 90 =
  east), ``pitch_deg`` its elevation above the horizontal (negative = looking down,
  the MAVLink gimbal convention), ``roll_deg`` a rotation about the optical axis
  (positive = right wing down: the camera's right side dips, so the scene turns
  counter-clockwise in the image).

The renderer (:mod:`sim.scene_render`) draws with the view and projection matrices this
module builds, so :meth:`Camera.project` lands on the pixel the renderer draws (checked
by a test to within one pixel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from coglance.errors import SimulationError

__all__ = [
    "AERIAL_SENSOR",
    "GROUND_SENSOR",
    "Camera",
    "CameraPose",
    "Intrinsics",
    "aerial_camera",
    "ground_camera",
]


@dataclass(frozen=True, kw_only=True)
class Intrinsics:
    """A distortion-free pinhole camera.

    Parameters
    ----------
    fx_px, fy_px
        Focal lengths in pixels (> 0).
    cx_px, cy_px
        Principal point in continuous pixel coordinates (centred: ``width/2, height/2``).
    width_px, height_px
        Image size these intrinsics belong to.
    name
        Where the numbers come from (camera and lens), for metadata.
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    name: str = ""

    def __post_init__(self) -> None:
        for key in ("fx_px", "fy_px", "cx_px", "cy_px"):
            v = getattr(self, key)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise SimulationError(f"intrinsics {key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if self.fx_px <= 0 or self.fy_px <= 0:
            raise SimulationError(
                f"intrinsics focal lengths must be > 0 px, got fx={self.fx_px}, fy={self.fy_px}"
            )
        for key in ("width_px", "height_px"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or not 8 <= v <= 8192:
                raise SimulationError(f"intrinsics {key} must be an integer in 8..8192, got {v!r}")

    @classmethod
    def from_sensor(
        cls,
        *,
        focal_mm: float,
        pixel_um: float,
        sensor_width_px: int,
        sensor_height_px: int,
        name: str,
    ) -> Intrinsics:
        """Intrinsics of a full sensor readout from its lens and pixel pitch."""
        return cls._centred(focal_mm * 1000.0 / pixel_um, sensor_width_px, sensor_height_px, name)

    @classmethod
    def from_fov(cls, *, width_px: int, height_px: int, hfov_deg: float, name: str) -> Intrinsics:
        """Square pixels, centred principal point, horizontal field of view in degrees."""
        if not 0.0 < hfov_deg < 170.0:
            raise SimulationError(f"hfov_deg must be in (0, 170), got {hfov_deg}")
        f = 0.5 * width_px / math.tan(math.radians(hfov_deg) / 2.0)
        return cls._centred(f, width_px, height_px, name)

    @classmethod
    def _centred(cls, f_px: float, width_px: int, height_px: int, name: str) -> Intrinsics:
        """Square pixels of focal length ``f_px`` and a centred principal point."""
        return cls(
            fx_px=f_px,
            fy_px=f_px,
            cx_px=width_px / 2.0,
            cy_px=height_px / 2.0,
            width_px=width_px,
            height_px=height_px,
            name=name,
        )

    def scaled(self, width_px: int, height_px: int) -> Intrinsics:
        """The same camera for its image resized to ``width_px × height_px``."""
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        return replace(
            self,
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=self.cx_px * sx,
            cy_px=self.cy_px * sy,
            width_px=width_px,
            height_px=height_px,
        )

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width_px / (2.0 * self.fx_px)))

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height_px / (2.0 * self.fy_px)))

    def matrix(self) -> np.ndarray:
        """The 3×3 camera matrix ``K`` (continuous pixel coordinates)."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def to_json(self) -> dict[str, object]:
        return {
            "fx_px": self.fx_px,
            "fy_px": self.fy_px,
            "cx_px": self.cx_px,
            "cy_px": self.cy_px,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "name": self.name,
        }


#: The drone's camera in the paper: Arducam HQ (Sony IMX477, 4056×3040, 1.55 µm pixels)
#: behind a 6 mm lens: about 55° × 43° field of view. Use ``.scaled(w, h)``.
AERIAL_SENSOR = Intrinsics.from_sensor(
    focal_mm=6.0,
    pixel_um=1.55,
    sensor_width_px=4056,
    sensor_height_px=3040,
    name="Arducam HQ IMX477, 6 mm lens",
)

#: The ground robot's camera in the paper's construction runs: a GoPro HERO10 in its
#: Linear (rectified) 4:3 mode, about 87° × 71° field of view. Use ``.scaled(w, h)``.
GROUND_SENSOR = Intrinsics.from_fov(
    width_px=4000, height_px=3000, hfov_deg=87.0, name="GoPro HERO10 Linear 4:3"
)


@dataclass(frozen=True, kw_only=True)
class CameraPose:
    """The camera's optical centre and orientation in ENU (see the module docstring)."""

    east_m: float
    north_m: float
    up_m: float
    yaw_deg: float
    pitch_deg: float
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for key in ("east_m", "north_m", "up_m", "yaw_deg", "pitch_deg", "roll_deg"):
            v = getattr(self, key)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise SimulationError(f"camera pose {key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if not -90.0 <= self.pitch_deg <= 90.0:
            raise SimulationError(f"camera pitch_deg must be in [-90, 90], got {self.pitch_deg}")

    @property
    def position(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    def rotation(self) -> np.ndarray:
        """3×3 matrix whose columns are the camera's right, down and forward axes in ENU."""
        yaw = math.radians(self.yaw_deg)
        pitch = math.radians(self.pitch_deg)
        roll = math.radians(self.roll_deg)
        forward = np.array(
            [math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch), math.sin(pitch)]
        )
        right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
        down = np.cross(forward, right)
        r = math.cos(roll) * right + math.sin(roll) * down
        d = -math.sin(roll) * right + math.cos(roll) * down
        return np.column_stack([r, d, forward])

    def to_json(self) -> dict[str, float]:
        return {
            "east_m": self.east_m,
            "north_m": self.north_m,
            "up_m": self.up_m,
            "yaw_deg": self.yaw_deg,
            "pitch_deg": self.pitch_deg,
            "roll_deg": self.roll_deg,
        }


@dataclass(frozen=True, kw_only=True)
class Camera:
    """A posed pinhole camera: projection, back-projection and renderer matrices."""

    intrinsics: Intrinsics
    pose: CameraPose

    @property
    def width_px(self) -> int:
        return self.intrinsics.width_px

    @property
    def height_px(self) -> int:
        return self.intrinsics.height_px

    def to_camera_frame(self, points_enu: np.ndarray) -> np.ndarray:
        """ENU points ``(n, 3)`` → camera coordinates ``(n, 3)`` (x right, y down, z fwd)."""
        pts = np.asarray(points_enu, dtype=float).reshape(-1, 3)
        return (pts - self.pose.position) @ self.pose.rotation()

    def project(self, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ENU points into the image.

        Parameters
        ----------
        points_enu
            ``(n, 3)`` east, north, up in metres.

        Returns
        -------
        uv : numpy.ndarray
            ``(n, 2)`` continuous pixel coordinates; meaningless where ``depth <= 0``.
        depth : numpy.ndarray
            ``(n,)`` distance along the optical axis in metres; ``<= 0`` is behind.
        """
        pc = self.to_camera_frame(points_enu)
        z = pc[:, 2]
        safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
        k = self.intrinsics
        uv = np.column_stack(
            [k.fx_px * pc[:, 0] / safe + k.cx_px, k.fy_px * pc[:, 1] / safe + k.cy_px]
        )
        return uv, z

    def pixel_rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit ENU directions ``(n, 3)`` of the rays through continuous pixels ``(n, 2)``.

        Every ray starts at :attr:`CameraPose.position`.
        """
        pts = np.asarray(uv, dtype=float).reshape(-1, 2)
        k = self.intrinsics
        d = np.column_stack(
            [(pts[:, 0] - k.cx_px) / k.fx_px, (pts[:, 1] - k.cy_px) / k.fy_px, np.ones(len(pts))]
        )
        d = d @ self.pose.rotation().T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def ground_points(self, uv: np.ndarray, *, up_m: float = 0.0) -> np.ndarray:
        """Where the rays through pixels ``(n, 2)`` meet the plane ``up = up_m``.

        Returns ``(n, 3)`` ENU points; a ray that never meets the plane (level or
        pointing up) gives a row of ``inf``.
        """
        rays = self.pixel_rays(uv)
        h = self.pose.up_m - up_m
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(rays[:, 2] < -1e-9, h / -rays[:, 2], np.inf)
        out = self.pose.position + rays * np.where(np.isfinite(t), t, 0.0)[:, None]
        out[~np.isfinite(t)] = np.inf
        return out

    # -- renderer matrices ---------------------------------------------------------
    def view_matrix_gl(self, *, origin_enu: np.ndarray | None = None) -> list[float]:
        """OpenGL view matrix (world → eye, column-major, 16 floats) for pybullet.

        ``origin_enu`` is where the renderer's world origin sits in ENU (the renderer
        keeps coordinates small around the scene); ``None`` means the ENU origin.
        """
        r = self.pose.rotation()
        # eye axes: x = right, y = up (= -down), z = backwards (= -forward)
        rot = np.vstack([r[:, 0], -r[:, 1], -r[:, 2]])
        eye = self.pose.position - (np.zeros(3) if origin_enu is None else np.asarray(origin_enu))
        m = np.eye(4)
        m[:3, :3] = rot
        m[:3, 3] = -rot @ eye
        return [float(x) for x in m.T.ravel()]

    def projection_matrix_gl(self, *, near_m: float, far_m: float) -> list[float]:
        """OpenGL projection matrix (column-major) that reproduces these intrinsics.

        TinyRenderer samples a pixel at the integer screen position of its column and
        stores rows bottom-up; the principal-point terms absorb both offsets, so the
        renderer's pixel ``(c, r)`` shows the ray through ``(c + 0.5, r + 0.5)``.
        """
        if not 0 < near_m < far_m:
            raise SimulationError(f"need 0 < near_m < far_m, got {near_m}, {far_m}")
        k = self.intrinsics
        w, h = k.width_px, k.height_px
        p = np.zeros((4, 4))
        p[0, 0] = 2.0 * k.fx_px / w
        p[0, 2] = 1.0 - (2.0 * k.cx_px - 1.0) / w
        p[1, 1] = 2.0 * k.fy_px / h
        p[1, 2] = (2.0 * k.cy_px + 1.0) / h - 1.0
        p[2, 2] = -(far_m + near_m) / (far_m - near_m)
        p[2, 3] = -2.0 * far_m * near_m / (far_m - near_m)
        p[3, 2] = -1.0
        return [float(x) for x in p.T.ravel()]

    def to_json(self) -> dict[str, object]:
        return {"intrinsics": self.intrinsics.to_json(), "pose": self.pose.to_json()}


def _posed(sensor: Intrinsics, width_px: int, height_px: int, **pose: float) -> Camera:
    return Camera(intrinsics=sensor.scaled(width_px, height_px), pose=CameraPose(**pose))


def aerial_camera(
    east_m: float,
    north_m: float,
    *,
    alt_m: float = 10.0,
    yaw_deg: float = 0.0,
    pitch_deg: float = -45.0,
    roll_deg: float = 0.0,
    width_px: int = 320,
    height_px: int = 240,
) -> Camera:
    """The drone's camera: IMX477 + 6 mm lens, default 10 m up, pitched 45° down."""
    return _posed(
        AERIAL_SENSOR,
        width_px,
        height_px,
        east_m=east_m,
        north_m=north_m,
        up_m=alt_m,
        yaw_deg=yaw_deg,
        pitch_deg=pitch_deg,
        roll_deg=roll_deg,
    )


def ground_camera(
    east_m: float,
    north_m: float,
    *,
    height_m: float = 0.5,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    width_px: int = 320,
    height_px: int = 240,
) -> Camera:
    """The ground robot's camera: GoPro HERO10 Linear, 0.5 m high, near-horizontal."""
    return _posed(
        GROUND_SENSOR,
        width_px,
        height_px,
        east_m=east_m,
        north_m=north_m,
        up_m=height_m,
        yaw_deg=yaw_deg,
        pitch_deg=pitch_deg,
        roll_deg=roll_deg,
    )
