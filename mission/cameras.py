"""Camera sources for a real drone (the simulated one lives in :mod:`mission.sim_wiring`).

``--camera`` names one of:

* an OpenCV source — a device index (``0``), a device path (``/dev/video0``) or a
  stream URL (``rtsp://…``, ``udp://…``): the latest frame is grabbed when the
  controller asks, with the telemetry pose;
* an image folder — ``DIR`` with images in name order, optionally a ``poses.json``
  (``{"<file name>": {"east_m", "north_m", "up_m", "yaw_deg", "pitch_deg"}}`` in the
  mission frame, e.g. from the camera's capture log): each capture takes the next
  image, with its logged pose when there is one, else the telemetry pose.

Intrinsics come from ``camera.json`` next to the images (``fx_px fy_px cx_px cy_px``) or
from ``--camera-hfov``; without them frames cannot be georeferenced, which is an error.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.errors import MissionFileError, PerceptionError
from coglance.mission.spec import MissionSpec
from coglance.perception.types import CameraIntrinsics, CameraPose, Frame, View

__all__ = ["FolderCamera", "OpenCVCamera", "open_camera"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


def _intrinsics_file(path: Path, width: int, height: int) -> CameraIntrinsics:
    try:
        d = json.loads(path.read_text())
        return CameraIntrinsics(
            fx_px=float(d["fx_px"]),
            fy_px=float(d["fy_px"]),
            cx_px=float(d["cx_px"]),
            cy_px=float(d["cy_px"]),
            width_px=int(d.get("width_px", width)),
            height_px=int(d.get("height_px", height)),
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MissionFileError(
            f"camera intrinsics unreadable ({exc}); expected a JSON object with fx_px, fy_px, "
            "cx_px, cy_px",
            path=path,
        ) from exc


class OpenCVCamera:
    """The latest frame of an OpenCV capture device or stream."""

    def __init__(
        self, source: str, *, intrinsics_json: Path | None, hfov_deg: float | None
    ) -> None:
        self.source = source
        src: Any = int(source) if source.isdigit() else source
        self.cap = cv2.VideoCapture(src)
        if not self.cap.isOpened():
            raise MissionFileError(
                f"cannot open camera {source!r}; give a device index, a device path or a "
                "stream URL OpenCV can read"
            )
        self.intrinsics_json = intrinsics_json
        self.hfov_deg = hfov_deg
        self._n = 0

    async def capture(self, pose: CameraPose, *, time_s: float) -> Frame:
        ok, img = await asyncio.to_thread(self.cap.read)
        if not ok or img is None:
            raise PerceptionError(f"camera {self.source!r} returned no frame")
        h, w = img.shape[:2]
        if self.intrinsics_json is not None:
            k = _intrinsics_file(self.intrinsics_json, w, h)
        elif self.hfov_deg is not None:
            k = CameraIntrinsics.from_fov(width_px=w, height_px=h, hfov_deg=self.hfov_deg)
        else:
            raise MissionFileError(
                f"camera {self.source!r} needs its intrinsics: --camera-intrinsics FILE or "
                "--camera-hfov DEG"
            )
        self._n += 1
        return Frame(
            image_bgr=np.ascontiguousarray(img),
            time_s=time_s,
            view=View.AERIAL,
            pose=pose,
            intrinsics=k,
            frame_id=f"cam{self._n:05d}",
        )


class FolderCamera:
    """Images from a folder, in name order, with logged poses when present."""

    def __init__(self, folder: Path, *, hfov_deg: float | None = None) -> None:
        self.folder = Path(folder)
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise MissionFileError(
                f"no images ({', '.join(IMAGE_SUFFIXES)}) in the camera folder", path=self.folder
            )
        poses_path = self.folder / "poses.json"
        self.poses: dict[str, Any] = {}
        if poses_path.is_file():
            try:
                self.poses = json.loads(poses_path.read_text())
            except ValueError as exc:
                raise MissionFileError(f"invalid JSON ({exc})", path=poses_path) from exc
        self.intrinsics_path = self.folder / "camera.json"
        self.hfov_deg = hfov_deg
        self._i = 0

    async def capture(self, pose: CameraPose, *, time_s: float) -> Frame:
        path = self.files[self._i % len(self.files)]
        self._i += 1
        img = cv2.imread(str(path))
        if img is None:
            raise PerceptionError(f"{path}: not an image OpenCV can read")
        h, w = img.shape[:2]
        if self.intrinsics_path.is_file():
            k = _intrinsics_file(self.intrinsics_path, w, h)
        elif self.hfov_deg is not None:
            k = CameraIntrinsics.from_fov(width_px=w, height_px=h, hfov_deg=self.hfov_deg)
        else:
            raise MissionFileError(
                "no camera.json (fx_px, fy_px, cx_px, cy_px) and no --camera-hfov", path=self.folder
            )
        logged = self.poses.get(path.name)
        if logged is not None:
            try:
                pose = CameraPose(
                    **{
                        k2: float(logged[k2])
                        for k2 in ("east_m", "north_m", "up_m", "yaw_deg", "pitch_deg")
                    }
                )
            except (KeyError, TypeError, ValueError) as exc:
                raise MissionFileError(
                    f"pose of {path.name} is incomplete ({exc})", path=self.folder / "poses.json"
                ) from exc
        return Frame(
            image_bgr=img,
            time_s=time_s,
            view=View.AERIAL,
            pose=pose,
            intrinsics=k,
            frame_id=path.stem,
        )


def open_camera(
    source: str | None,
    spec: MissionSpec,
    *,
    hfov_deg: float | None = None,
    intrinsics_json: Path | None = None,
) -> Any:
    """The camera for a real drone (``--camera``)."""
    del spec
    if source is None:
        raise MissionFileError(
            "a real drone needs a camera source: --camera DEVICE|URL|FOLDER "
            "(the embedded simulation renders its own)"
        )
    p = Path(source)
    if p.is_dir():
        return FolderCamera(p, hfov_deg=hfov_deg)
    return OpenCVCamera(source, intrinsics_json=intrinsics_json, hfov_deg=hfov_deg)
