"""Georeferencing: image pixels → points and areas on the ground, in ENU metres.

The camera is a distortion-free pinhole (:class:`~perception.types.CameraIntrinsics`)
at a pose (:class:`~perception.types.CameraPose`). A pixel's viewing ray is cast from
the optical centre through the pixel and intersected with the horizontal ground plane
``up = ground_up_m`` (0 by default: flat ground at the site origin's height).

Conventions, precisely:

* Pixels: continuous coordinates, ``u`` right, ``v`` down, pixel ``(col, row)`` has its
  centre at ``(col + 0.5, row + 0.5)``; ``cx_px, cy_px`` are in the same coordinates.
  The normalised ray of ``(u, v)`` in the camera frame is
  ``((u - cx) / fx, (v - cy) / fy, 1)`` with camera axes x = right, y = down,
  z = forward (OpenCV).
* Pose: ``yaw_deg`` is the compass heading of the optical axis (0 = north, 90 = east),
  ``pitch_deg`` its elevation (negative = down), ``roll_deg`` a rotation about it
  (positive = the camera's right side goes down). With ``ψ`` = yaw, ``θ`` = pitch, in
  ENU::

      forward = ( sin ψ cos θ,  cos ψ cos θ,  sin θ )
      right₀  = ( cos ψ,       −sin ψ,        0     )
      down₀   = forward × right₀
      right   =  cos φ · right₀ + sin φ · down₀        (φ = roll)
      down    = −sin φ · right₀ + cos φ · down₀

  so the camera-to-ENU rotation is ``R = [right | down | forward]`` (columns).
* A ray that does not descend to the ground in front of the camera (at or above the
  horizon, or farther than ``max_range_m``) raises :class:`PerceptionError`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from coglance.errors import PerceptionError
from coglance.labels import PlatformLabel
from coglance.perception.types import (
    CameraIntrinsics,
    CameraPose,
    Detection,
    Frame,
    OcclusionPrediction,
    PixelBox,
)

__all__ = [
    "COVER_HEIGHT_M",
    "DEFAULT_MAX_RANGE_M",
    "Camera",
    "box_to_ground_point",
    "georeference_detection",
    "georeference_occlusion",
    "ground_metres_per_pixel",
    "locate_detection",
    "locate_occlusion",
    "mask_to_footprint",
    "occlusion_footprint",
]

#: Rays meeting the ground farther than this (slant range, metres) are refused: at
#: grazing angles one pixel spans many metres, so such points are not worth having.
DEFAULT_MAX_RANGE_M = 200.0

#: Height above the ground (m) at which the silhouette of an overhead cover is cast.
#: A camera sees a canopy or a roof from above and the side, so its mask cast onto the
#: ground lands metres behind the ground it hides (tree canopies in this simulator span
#: about 2–5 m). With the simulator's true masks from mission-like aerial views, a
#: tree's cast footprint overlaps its own by ≥ 0.2 (of the smaller area) in 34 % of
#: views cast at 0 m, 76 % at 2 m, 88 % at 2.5 m, 85 % at 3 m (docs/perception.md).
COVER_HEIGHT_M = 2.5

# Mask pieces smaller than this many pixels are speckle, not part of a footprint.
_MIN_PIECE_PX = 4.0


@dataclass(frozen=True, kw_only=True)
class Camera:
    """A posed pinhole camera: the geometry of one frame."""

    intrinsics: CameraIntrinsics
    pose: CameraPose

    @classmethod
    def of(cls, frame: Frame) -> Camera:
        """The camera of a frame; :class:`PerceptionError` if the frame lacks geometry."""
        if frame.pose is None or frame.intrinsics is None:
            missing = "pose" if frame.pose is None else "intrinsics"
            which = f"frame {frame.frame_id}" if frame.frame_id else "the frame"
            raise PerceptionError(f"{which} has no camera {missing}; it cannot be georeferenced")
        return cls(intrinsics=frame.intrinsics, pose=frame.pose)

    # -- geometry -----------------------------------------------------------------
    def rotation(self) -> np.ndarray:
        """``(3, 3)`` camera-to-ENU rotation; columns are right, down, forward (read-only)."""
        return self._rotation

    @functools.cached_property
    def _rotation(self) -> np.ndarray:
        psi = math.radians(self.pose.yaw_deg)
        theta = math.radians(self.pose.pitch_deg)
        phi = math.radians(self.pose.roll_deg)
        forward = np.array(
            [math.sin(psi) * math.cos(theta), math.cos(psi) * math.cos(theta), math.sin(theta)]
        )
        right0 = np.array([math.cos(psi), -math.sin(psi), 0.0])
        down0 = np.cross(forward, right0)
        right = math.cos(phi) * right0 + math.sin(phi) * down0
        down = -math.sin(phi) * right0 + math.cos(phi) * down0
        rot = np.column_stack([right, down, forward])
        rot.setflags(write=False)
        return rot

    def rays_enu(self, uv_px: np.ndarray) -> np.ndarray:
        """Viewing-ray directions (not normalised; camera-frame z = 1) in ENU.

        Parameters
        ----------
        uv_px
            ``(N, 2)`` continuous pixel coordinates.

        Returns
        -------
        numpy.ndarray
            ``(N, 3)`` directions.
        """
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
        k = self.intrinsics
        cam = np.column_stack(
            [(uv[:, 0] - k.cx_px) / k.fx_px, (uv[:, 1] - k.cy_px) / k.fy_px, np.ones(len(uv))]
        )
        return cam @ self.rotation().T

    def pixels_to_ground(
        self,
        uv_px: np.ndarray,
        *,
        ground_up_m: float = 0.0,
        max_range_m: float | None = DEFAULT_MAX_RANGE_M,
    ) -> np.ndarray:
        """Cast pixels onto the ground plane.

        Parameters
        ----------
        uv_px
            ``(N, 2)`` continuous pixel coordinates.
        ground_up_m
            Height of the ground plane in ENU metres.
        max_range_m
            Largest accepted slant range from the camera, metres; ``None`` = no limit.

        Returns
        -------
        numpy.ndarray
            ``(N, 2)`` ``(east_m, north_m)`` ground points.

        Raises
        ------
        PerceptionError
            If any ray does not meet the ground in front of the camera within range.
        """
        uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
        d = self.rays_enu(uv)
        height = self.pose.up_m - ground_up_m
        if height <= 0:
            raise PerceptionError(
                f"camera is {height:.3f} m above the ground plane (up_m={self.pose.up_m}, "
                f"ground_up_m={ground_up_m}); it must be above it to see the ground"
            )
        dz = d[:, 2]
        # dz < 0: the ray descends. Tiny |dz| means the ray grazes the horizon.
        with np.errstate(divide="ignore"):
            t = np.where(dz < -1e-12, height / np.maximum(-dz, 1e-300), np.inf)
        slant = t * np.linalg.norm(d, axis=1)
        bad = ~np.isfinite(t)
        if max_range_m is not None:
            bad |= slant > max_range_m
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            u, v = uv[i]
            if not np.isfinite(t[i]):
                why = "points at or above the horizon"
            else:
                why = f"meets the ground {slant[i]:.0f} m away, beyond max_range_m={max_range_m}"
            raise PerceptionError(
                f"pixel (u={u:.1f}, v={v:.1f}) {why}; only pixels below the horizon can be "
                "georeferenced"
            )
        c = self.pose.position_enu_m
        return c[None, :2] + t[:, None] * d[:, :2]

    def pixel_to_ground(
        self,
        u_px: float,
        v_px: float,
        *,
        ground_up_m: float = 0.0,
        max_range_m: float | None = DEFAULT_MAX_RANGE_M,
    ) -> tuple[float, float]:
        """One pixel → ``(east_m, north_m)`` on the ground (see :meth:`pixels_to_ground`)."""
        p = self.pixels_to_ground(
            np.array([[u_px, v_px]]), ground_up_m=ground_up_m, max_range_m=max_range_m
        )
        return float(p[0, 0]), float(p[0, 1])

    def project(self, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ENU points → continuous pixel coordinates.

        Parameters
        ----------
        points_enu
            ``(N, 3)`` ENU metres.

        Returns
        -------
        uv_px, in_front
            ``(N, 2)`` pixel coordinates (meaningless where ``in_front`` is False) and
            ``(N,)`` bool: the point is in front of the camera.
        """
        p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
        cam = (p - self.pose.position_enu_m[None, :]) @ self.rotation()
        z = cam[:, 2]
        in_front = z > 1e-9
        zs = np.where(in_front, z, 1.0)
        k = self.intrinsics
        uv = np.column_stack(
            [k.fx_px * cam[:, 0] / zs + k.cx_px, k.fy_px * cam[:, 1] / zs + k.cy_px]
        )
        return uv, in_front

    def ground_half_plane(
        self, *, ground_up_m: float = 0.0, max_range_m: float | None = DEFAULT_MAX_RANGE_M
    ) -> tuple[float, float, float] | None:
        """``(a, b, c)`` with ``a·u + b·v + c ≤ 0`` for pixels that see the ground in range.

        The exact set is bounded by a conic; this half-plane lies inside it and keeps
        every ray's slant range ≤ ``max_range_m`` (a straight line in the image, so the
        ground image of a polygon clipped to it is the polygon of its cast vertices).
        ``None`` when the camera is not above the ground plane.
        """
        height = self.pose.up_m - ground_up_m
        if height <= 0:
            return None
        k = self.intrinsics
        rot = self._rotation
        # The ray's up component is linear in the pixel: dir_z(u, v) = a·u + b·v + c.
        a = rot[2, 0] / k.fx_px
        b = rot[2, 1] / k.fy_px
        c = rot[2, 2] - rot[2, 0] * k.cx_px / k.fx_px - rot[2, 1] * k.cy_px / k.fy_px
        if max_range_m is None:
            kappa = 1e-9
        else:
            # |dir| is largest at the image corner farthest from the principal point.
            xc = np.array([0.0, k.width_px]) - k.cx_px
            yc = np.array([0.0, k.height_px]) - k.cy_px
            dmax = math.sqrt(
                1.0 + (np.abs(xc).max() / k.fx_px) ** 2 + (np.abs(yc).max() / k.fy_px) ** 2
            )
            kappa = height / max_range_m * dmax
        return (float(a), float(b), float(c + kappa))

    def below_horizon_region(
        self, *, ground_up_m: float = 0.0, max_range_m: float | None = DEFAULT_MAX_RANGE_M
    ) -> Polygon:
        """The image region (pixel coordinates) of :meth:`ground_half_plane`; may be empty."""
        plane = self.ground_half_plane(ground_up_m=ground_up_m, max_range_m=max_range_m)
        if plane is None:
            return Polygon()
        k = self.intrinsics
        w, h = float(k.width_px), float(k.height_px)
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
        vals = corners @ np.array(plane[:2]) + plane[2]
        # Sutherland–Hodgman against one edge.
        out: list[tuple[float, float]] = []
        for i in range(4):
            p, q = corners[i], corners[(i + 1) % 4]
            fp, fq = vals[i], vals[(i + 1) % 4]
            if fp <= 0:
                out.append((float(p[0]), float(p[1])))
            if (fp <= 0) != (fq <= 0):
                t = fp / (fp - fq)
                r = p + t * (q - p)
                out.append((float(r[0]), float(r[1])))
        if len(out) < 3:
            return Polygon()
        poly = Polygon(out)
        return poly if poly.area > 0 else Polygon()


def _mask_polygon_px(mask: np.ndarray, simplify_px: float) -> BaseGeometry:
    """A mask's outline as a shapely (multi)polygon in continuous pixel coordinates.

    Contours (OpenCV, on the mask's bounding rectangle only) run through the centres
    of boundary pixels; they are simplified (Douglas–Peucker, ``simplify_px``) and grown
    by half a pixel with square caps and mitred corners so the outline follows the pixel
    edges (one pixel → area 1). Holes are shrunk likewise.
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    x, y, w, h = cv2.boundingRect(m)
    if w == 0 or h == 0:
        return Polygon()
    contours, hierarchy = cv2.findContours(
        m[y : y + h, x : x + w], cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE, offset=(x, y)
    )
    pieces: list[BaseGeometry] = []
    holes: list[BaseGeometry] = []
    for i, cnt in enumerate(contours):
        if simplify_px > 0 and len(cnt) > 4:
            cnt = cv2.approxPolyDP(cnt, simplify_px, True)
        pts = cnt.reshape(-1, 2).astype(np.float64) + 0.5  # pixel index → pixel centre
        geom: BaseGeometry
        if len(pts) == 1:
            geom = shapely.Point(pts[0])
        elif len(pts) == 2:
            geom = shapely.LineString(pts)
        else:
            geom = Polygon(pts)
            if not geom.is_valid:
                # A one-pixel-wide sliver is a zero-area polygon; make_valid gives lines.
                geom = shapely.make_valid(geom)
        is_hole = hierarchy[0][i][3] >= 0
        (holes if is_hole else pieces).append(geom)
    if not pieces:
        return Polygon()
    union = pieces[0] if len(pieces) == 1 else shapely.unary_union(pieces)
    outline = union.buffer(0.5, cap_style="square", join_style="mitre")
    if holes:
        # Hole contours run through the object's pixels around the hole: shrink them.
        hole = shapely.unary_union([Polygon(h.exterior) for h in holes if isinstance(h, Polygon)])
        outline = outline.difference(hole.buffer(-0.5, join_style="mitre"))
    return outline


def mask_to_footprint(
    mask: np.ndarray,
    camera: Camera,
    *,
    ground_up_m: float = 0.0,
    max_range_m: float | None = DEFAULT_MAX_RANGE_M,
    simplify_px: float = 1.0,
) -> Polygon | MultiPolygon:
    """The ground area a mask covers, as an ENU polygon.

    The mask's outline (pixel edges, simplified by ``simplify_px``) is clipped to the
    part of the image that sees the ground within range
    (:meth:`Camera.below_horizon_region`) and its vertices are cast onto the ground
    plane. For an object standing on the ground this is the ground its image hides,
    from its base out to where the rays over its top land.

    Parameters
    ----------
    mask
        ``(H, W)`` bool with ``H, W`` the intrinsics' image size.

    Returns
    -------
    Polygon | MultiPolygon
        ENU metres (x = east, y = north).

    Raises
    ------
    PerceptionError
        The mask has the wrong size, is empty, or lies entirely above the horizon.
    """
    m = np.asarray(mask)
    k = camera.intrinsics
    if m.shape != (k.height_px, k.width_px):
        raise PerceptionError(
            f"mask is {m.shape[1] if m.ndim == 2 else '?'}x{m.shape[0]} px but the camera "
            f"image is {k.width_px}x{k.height_px}"
        )
    outline = _mask_polygon_px(m, simplify_px)
    if outline.is_empty:
        raise PerceptionError("mask is empty; there is no footprint to georeference")
    plane = camera.ground_half_plane(ground_up_m=ground_up_m, max_range_m=max_range_m)
    if plane is None:
        raise PerceptionError(
            f"camera is not above the ground plane (up_m={camera.pose.up_m}, "
            f"ground_up_m={ground_up_m}); nothing can be georeferenced"
        )
    x0, y0, x1, y1 = outline.bounds
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    if np.all(corners @ np.array(plane[:2]) + plane[2] <= 0):
        clipped = outline  # wholly below the horizon: the usual aerial case, no clip needed
    else:
        region = camera.below_horizon_region(ground_up_m=ground_up_m, max_range_m=max_range_m)
        clipped = outline.intersection(region)
    polys = [
        g
        for g in getattr(clipped, "geoms", [clipped])
        if isinstance(g, Polygon) and g.area >= _MIN_PIECE_PX
    ]
    if not polys:
        raise PerceptionError(
            "mask lies entirely at or above the horizon (or beyond max_range_m); "
            "it has no ground footprint"
        )
    out: list[Polygon] = []
    for poly in polys:
        shell = _cast_ring(np.asarray(poly.exterior.coords), camera, ground_up_m)
        holes = [_cast_ring(np.asarray(r.coords), camera, ground_up_m) for r in poly.interiors]
        out.append(Polygon(shell, holes))
    geom = shapely.make_valid(shapely.unary_union(out))
    pieces = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon)]
    return pieces[0] if len(pieces) == 1 else MultiPolygon(pieces)


def _cast_ring(coords: np.ndarray, camera: Camera, ground_up_m: float) -> np.ndarray:
    # Vertices lie inside the clip region, so no range limit is needed (points on the
    # clip line itself are exactly at the limit).
    return camera.pixels_to_ground(coords[:, :2], ground_up_m=ground_up_m, max_range_m=None)


def box_to_ground_point(
    box: PixelBox,
    camera: Camera,
    *,
    ground_up_m: float = 0.0,
    max_range_m: float | None = DEFAULT_MAX_RANGE_M,
) -> tuple[float, float]:
    """Where a standing object in ``box`` touches the ground: its bottom centre, cast.

    Returns
    -------
    tuple
        ``(east_m, north_m)``.
    """
    u, v = box.bottom_centre_px
    return camera.pixel_to_ground(u, v, ground_up_m=ground_up_m, max_range_m=max_range_m)


def ground_metres_per_pixel(
    box: PixelBox,
    camera: Camera,
    *,
    ground_up_m: float = 0.0,
    max_range_m: float | None = DEFAULT_MAX_RANGE_M,
) -> float:
    """How far the ground point of ``box`` moves per pixel its bottom edge is off.

    Half the ground distance between the casts of the pixels one row above and one row
    below the bottom centre. From the air it is centimetres; from a camera 0.5 m up it
    grows with the square of the range (≈ R²/(h·f): about 1 m at 10 m with f = 300 px),
    so a box edge a pixel or two off puts a far sighting metres from the person.

    Returns
    -------
    float
        Metres per pixel; ``inf`` when the row above does not meet the ground within
        ``max_range_m`` (the point sits at the horizon).
    """
    u, v = box.bottom_centre_px
    try:
        pts = camera.pixels_to_ground(
            np.array([[u, v - 1.0], [u, v + 1.0]]), ground_up_m=ground_up_m, max_range_m=max_range_m
        )
    except PerceptionError:
        return math.inf
    return float(np.hypot(*(pts[0] - pts[1]))) / 2.0


def occlusion_footprint(
    pred: OcclusionPrediction,
    camera: Camera,
    *,
    ground_up_m: float = 0.0,
    cover_height_m: float = COVER_HEIGHT_M,
) -> Polygon | MultiPolygon:
    """The ground an occlusion hides, as an ENU polygon.

    Screens (walls, vehicles, thickets: label ``either`` or ``both``) stand on the
    ground, so their mask is cast onto the ground plane (:func:`mask_to_footprint`).
    An overhead cover — most probable label ``ground``: the drone cannot see under it —
    is cast onto the plane ``cover_height_m`` above the ground, which puts its
    footprint under the canopy or roof instead of behind it. A camera not at least
    1 m above that plane (the ground robot's) casts onto the ground.
    """
    plane = ground_up_m
    if (
        pred.label is PlatformLabel.GROUND
        and cover_height_m > 0.0
        and camera.pose.up_m - ground_up_m >= cover_height_m + 1.0
    ):
        plane = ground_up_m + cover_height_m
    return mask_to_footprint(pred.mask, camera, ground_up_m=plane)


def locate_occlusion(
    pred: OcclusionPrediction,
    camera: Camera,
    *,
    ground_up_m: float = 0.0,
    cover_height_m: float = COVER_HEIGHT_M,
) -> OcclusionPrediction:
    """A copy of ``pred`` with its ENU footprint (:func:`occlusion_footprint`)."""
    fp = occlusion_footprint(pred, camera, ground_up_m=ground_up_m, cover_height_m=cover_height_m)
    return replace(pred, footprint_enu=fp)


def locate_detection(det: Detection, camera: Camera, *, ground_up_m: float = 0.0) -> Detection:
    """A copy of ``det`` with its ENU ground point and its metres per pixel of box edge."""
    return replace(
        det,
        ground_point_enu=box_to_ground_point(det.box, camera, ground_up_m=ground_up_m),
        ground_m_per_px=ground_metres_per_pixel(det.box, camera, ground_up_m=ground_up_m),
    )


def georeference_occlusion(
    pred: OcclusionPrediction,
    frame: Frame,
    *,
    ground_up_m: float = 0.0,
    cover_height_m: float = COVER_HEIGHT_M,
) -> OcclusionPrediction:
    """:func:`locate_occlusion` with the frame's camera."""
    return locate_occlusion(
        pred, Camera.of(frame), ground_up_m=ground_up_m, cover_height_m=cover_height_m
    )


def georeference_detection(det: Detection, frame: Frame, *, ground_up_m: float = 0.0) -> Detection:
    """:func:`locate_detection` with the frame's camera."""
    return locate_detection(det, Camera.of(frame), ground_up_m=ground_up_m)
