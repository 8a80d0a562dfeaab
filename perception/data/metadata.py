"""Per-frame metadata (camera pose, intrinsics, view) read tolerantly from JSON.

Datasets may carry one JSON document per image with the camera's pose and intrinsics
and whether the frame is an aerial or a ground view. The exact field names are not
fixed across producers (our simulator, other tools, hand-written files), so this
reader looks for each quantity under a handful of common spellings, at the top level
or nested one or two levels down (``camera``, ``pose``, ``intrinsics`` …), and leaves
anything it cannot find as ``None``. It never guesses units: angles are degrees unless
a key says ``_rad``; positions are ENU metres.

Recognised spellings (first match wins, case-insensitive):

* view: ``view``, ``camera_view``, ``view_kind``, ``platform``, ``robot``, ``camera``/
  ``kind`` when a string; values ``aerial|air|drone|uav|uas`` or
  ``ground|ugv|quadruped|spot|legged``.
* position: ``position_enu_m`` / ``enu_m`` / ``position_m`` / ``position`` as
  ``[e, n, u]`` or ``{east|e|x, north|n|y, up|u|z|alt}`` (each optionally ``_m``).
* attitude: ``yaw_deg|yaw``, ``pitch_deg|pitch``, ``roll_deg|roll`` (or ``*_rad``);
  also ``gimbal_pitch_deg`` when no camera pitch is given.
* intrinsics: ``fx, fy, cx, cy`` (optionally ``_px``) with ``width|w|image_width`` and
  ``height|h|image_height``, or a 3×3 matrix under ``K|camera_matrix|matrix``.
* time: ``time_s|timestamp_s|stamp_s|t_s|time|timestamp``; scene: ``scene_id|scene|
  scene_seed``.
* people and distractors in view (what ``coglance sim dataset`` writes under
  ``targets``; also ``objects``): per entry ``category|class|label``, the visible box
  ``box_px|bbox_px`` ``[x0, y0, x1, y1]`` in pixels, ``visible_fraction`` (or
  ``visible_px`` / ``full_px``) and ``object_id|id``. The readers use them to give each
  box label its visible fraction (:attr:`perception.data.samples.Sample.visible_fraction`).

The simulator's files (``meta/<split>/<stem>.json``) hold ``view``, ``scene``,
``camera.intrinsics`` and ``camera.pose`` (``east_m, north_m, up_m, yaw_deg, pitch_deg,
roll_deg``) and ``targets``; a test reads a freshly generated dataset to keep the two
sides in step.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coglance.errors import CoGlanceError, PerceptionError
from coglance.perception.types import CameraIntrinsics, CameraPose, View

__all__ = ["FrameMetadata", "TargetMeta", "find_metadata", "parse_metadata", "read_metadata"]

_VIEW_WORDS = {
    View.AERIAL: ("aerial", "air", "drone", "uav", "uas", "multicopter"),
    View.GROUND: ("ground", "ugv", "quadruped", "spot", "legged"),
}
_MAX_DEPTH = 3


@dataclass(frozen=True, kw_only=True)
class TargetMeta:
    """A person or distractor listed in a frame's metadata.

    Parameters
    ----------
    category
        Class name as the producer wrote it (``person``, ``distractor`` …), or ``None``.
    box_px
        Box of the *visible* pixels, ``(x0, y0, x1, y1)`` continuous pixel coordinates,
        or ``None`` (fully hidden).
    visible_fraction
        Visible share of the unoccluded object, ``[0, 1]``, or ``None`` if not given.
    object_id
        The producer's id, or ``None``.
    """

    category: str | None = None
    box_px: tuple[float, float, float, float] | None = None
    visible_fraction: float | None = None
    object_id: str | None = None


@dataclass(frozen=True, kw_only=True, eq=False)
class FrameMetadata:
    """What a frame's metadata told us; every field may be ``None``.

    ``targets`` is ``None`` when the document lists no people/distractors at all, and
    an empty tuple when it lists an empty ``targets`` array.

    ``raw`` keeps the whole document so later code can reach producer-specific fields.
    """

    view: View | None = None
    pose: CameraPose | None = None
    intrinsics: CameraIntrinsics | None = None
    time_s: float | None = None
    scene_id: str | None = None
    targets: tuple[TargetMeta, ...] | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)


def read_metadata(path: Path, *, image_size: tuple[int, int] | None = None) -> FrameMetadata:
    """Read one metadata JSON file.

    Parameters
    ----------
    path
        The JSON file.
    image_size
        ``(width_px, height_px)`` of the image, used when the intrinsics omit it.

    Raises
    ------
    PerceptionError
        The file is unreadable or not a JSON object.
    """
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise PerceptionError(f"{path}: cannot read frame metadata: {exc}") from exc
    if not isinstance(doc, dict):
        raise PerceptionError(f"{path}: frame metadata must be a JSON object")
    return parse_metadata(doc, image_size=image_size)


def parse_metadata(
    doc: Mapping[str, Any], *, image_size: tuple[int, int] | None = None
) -> FrameMetadata:
    """Pull view, pose, intrinsics, time and scene out of a metadata document."""
    return FrameMetadata(
        view=_view(doc),
        pose=_pose(doc),
        intrinsics=_intrinsics(doc, image_size),
        time_s=_number(
            _find(doc, ("time_s", "timestamp_s", "stamp_s", "t_s", "time", "timestamp"))
        ),
        scene_id=_text(_find(doc, ("scene_id", "scene", "scene_seed"))),
        targets=_targets(doc),
        raw=doc,
    )


# -- searching ------------------------------------------------------------------------
def _find(doc: Any, keys: Iterable[str], depth: int = 0) -> Any:
    """Breadth-first: the value of the first key found at the shallowest level."""
    if not isinstance(doc, Mapping) or depth > _MAX_DEPTH:
        return None
    lowered = {str(k).lower(): v for k, v in doc.items()}
    for k in keys:
        if k in lowered and lowered[k] is not None:
            return lowered[k]
    for v in lowered.values():
        if isinstance(v, Mapping):
            hit = _find(v, keys, depth + 1)
            if hit is not None:
                return hit
    return None


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def _text(v: Any) -> str | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, str | int):
        return str(v)
    return None


def _view_word(v: Any) -> View | None:
    if not isinstance(v, str):
        return None
    word = v.strip().lower()
    for view, words in _VIEW_WORDS.items():
        if word in words or any(word.startswith(w + "_") for w in words):
            return view
    return None


def _view(doc: Mapping[str, Any]) -> View | None:
    for key in (
        "view",
        "camera_view",
        "view_kind",
        "platform",
        "robot",
        "robot_kind",
        "vehicle",
        "camera",
        "kind",
        "camera_kind",
    ):
        hit = _view_word(_find(doc, (key,)))
        if hit is not None:
            return hit
    return None


def _angle(doc: Mapping[str, Any], name: str, extra: tuple[str, ...] = ()) -> float | None:
    deg = _number(_find(doc, (f"{name}_deg", name, *extra)))
    if deg is not None:
        return deg
    rad = _number(_find(doc, (f"{name}_rad",)))
    return None if rad is None else math.degrees(rad)


def _position(doc: Mapping[str, Any]) -> tuple[float, float, float] | None:
    v = _find(doc, ("position_enu_m", "enu_m", "position_m", "position", "enu", "xyz"))
    if isinstance(v, list | tuple) and len(v) == 3:
        xyz = [_number(c) for c in v]
        if all(c is not None for c in xyz):
            return (xyz[0], xyz[1], xyz[2])  # type: ignore[return-value]
        return None
    holder = v if isinstance(v, Mapping) else doc
    axes = []
    for names in (
        ("east_m", "east", "e_m", "e", "x_m", "x"),
        ("north_m", "north", "n_m", "n", "y_m", "y"),
        ("up_m", "up", "u_m", "u", "z_m", "z", "alt_m", "altitude_m", "height_m"),
    ):
        c = _number(_find(holder, names))
        if c is None:
            return None
        axes.append(c)
    return (axes[0], axes[1], axes[2])


def _pose(doc: Mapping[str, Any]) -> CameraPose | None:
    scope = _find(doc, ("camera_pose", "pose"))
    scopes = [scope, doc] if isinstance(scope, Mapping) else [doc]

    def first(get: Any) -> Any:
        for s in scopes:
            v = get(s)
            if v is not None:
                return v
        return None

    pos = first(_position)
    yaw = first(lambda s: _angle(s, "yaw", ("heading_deg",)))
    pitch = first(lambda s: _angle(s, "pitch", ("gimbal_pitch_deg",)))
    if pos is None or yaw is None or pitch is None:
        return None
    roll = first(lambda s: _angle(s, "roll")) or 0.0
    try:
        return CameraPose(
            east_m=pos[0], north_m=pos[1], up_m=pos[2], yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll
        )
    except CoGlanceError:
        return None


def _intrinsics(
    doc: Mapping[str, Any], image_size: tuple[int, int] | None
) -> CameraIntrinsics | None:
    scope = _find(doc, ("intrinsics", "camera_intrinsics", "camera_info")) or doc
    if not isinstance(scope, Mapping):
        return None
    fx = _number(_find(scope, ("fx_px", "fx")))
    fy = _number(_find(scope, ("fy_px", "fy")))
    cx = _number(_find(scope, ("cx_px", "cx")))
    cy = _number(_find(scope, ("cy_px", "cy")))
    if fx is None or fy is None or cx is None or cy is None:
        k = _find(scope, ("k", "camera_matrix", "matrix"))
        flat = _flatten(k)
        if flat is None or len(flat) != 9:
            return None
        fx, fy, cx, cy = flat[0], flat[4], flat[2], flat[5]
    w = _number(_find(scope, ("width_px", "width", "w", "image_width")))
    h = _number(_find(scope, ("height_px", "height", "h", "image_height")))
    if (w is None or h is None) and image_size is not None:
        w, h = float(image_size[0]), float(image_size[1])
    if w is None or h is None:
        return None
    try:
        return CameraIntrinsics(
            fx_px=fx, fy_px=fy, cx_px=cx, cy_px=cy, width_px=int(w), height_px=int(h)
        )
    except CoGlanceError:
        return None


def _flatten(k: Any) -> list[float] | None:
    if not isinstance(k, list | tuple):
        return None
    flat: list[Any] = []
    for row in k:
        if isinstance(row, list | tuple):
            flat.extend(row)
        else:
            flat.append(row)
    nums = [_number(v) for v in flat]
    return None if any(v is None for v in nums) else nums  # type: ignore[return-value]


def _box(v: Any) -> tuple[float, float, float, float] | None:
    if not isinstance(v, list | tuple) or len(v) != 4:
        return None
    b = [_number(c) for c in v]
    if any(c is None for c in b) or b[2] < b[0] or b[3] < b[1]:  # type: ignore[operator]
        return None
    return (b[0], b[1], b[2], b[3])  # type: ignore[return-value]


def _fraction(entry: Mapping[str, Any]) -> float | None:
    f = _number(_find(entry, ("visible_fraction", "visibility", "visible")))
    if f is None:
        vis = _number(_find(entry, ("visible_px",)))
        full = _number(_find(entry, ("full_px",)))
        f = vis / full if vis is not None and full else None
    return f if f is not None and 0.0 <= f <= 1.0 else None


def _targets(doc: Mapping[str, Any]) -> tuple[TargetMeta, ...] | None:
    lowered = {str(k).lower(): v for k, v in doc.items()}
    entries = next((lowered[k] for k in ("targets", "objects") if k in lowered), None)
    if not isinstance(entries, list):
        return None
    out = []
    for e in entries:
        if not isinstance(e, Mapping):
            continue
        low = {str(k).lower(): v for k, v in e.items()}
        out.append(
            TargetMeta(
                category=_text(
                    next((low[k] for k in ("category", "class", "label") if k in low), None)
                ),
                box_px=_box(next((low[k] for k in ("box_px", "bbox_px") if k in low), None)),
                visible_fraction=_fraction(low),
                object_id=_text(next((low[k] for k in ("object_id", "id") if k in low), None)),
            )
        )
    return tuple(out)


def find_metadata(root: Path, split: str, image: Path, extra_dir: str | None) -> Path | None:
    """The per-frame metadata JSON of an image, if there is one: the first file found
    at ``<d>/<split>/<stem>.json`` or ``<d>/<stem>.json`` for ``d`` in ``extra_dir``,
    ``metadata``, ``meta`` (relative to ``root`` unless absolute), else beside the image
    (``<stem>.json``)."""
    stem = image.stem
    dirs = [d for d in (extra_dir, "metadata", "meta") if d]
    candidates = []
    for d in dirs:
        base = Path(d) if Path(d).is_absolute() else root / d
        candidates += [base / split / f"{stem}.json", base / f"{stem}.json"]
    candidates.append(image.with_suffix(".json"))
    for c in candidates:
        if c.is_file():
            return c
    return None
