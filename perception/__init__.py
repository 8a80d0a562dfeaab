"""Perception: frames → occlusion masks with platform labels, and person detections.

What the mission controller uses (no PyTorch needed at run time)::

    from coglance.perception import (
        CameraIntrinsics, CameraPose, Frame, OcclusionSegmenter, PersonDetector,
    )

    seg = OcclusionSegmenter("occlusion.onnx", threads=2)
    det = PersonDetector("detector.onnx", threads=2)
    frame = Frame(image_bgr=img, pose=pose, intrinsics=intrinsics, time_s=t)
    for occ in seg.predict(frame):      # OcclusionPrediction: mask, probs, footprint_enu
        ...
    for d in det.predict(frame):        # Detection: box, probs, ground_point_enu
        ...

Layout: :mod:`perception.types` (data types), :mod:`perception.georef` (pixels → ENU),
:mod:`perception.runtime` and :mod:`perception.yolo_backend` (onnxruntime backends),
:mod:`perception.decode` / :mod:`perception.letterbox` (numpy pre/post-processing),
:mod:`perception.data` (YOLO / COCO / metadata readers), :mod:`perception.evaluation`
(metrics), and the PyTorch side: :mod:`perception.models`, :mod:`perception.training`,
:mod:`perception.export`.
"""

from coglance.perception.georef import Camera
from coglance.perception.runtime import OcclusionSegmenter, PersonDetector
from coglance.perception.types import (
    CameraIntrinsics,
    CameraPose,
    Detection,
    Frame,
    OcclusionPrediction,
    PixelBox,
    View,
)

__all__ = [
    "Camera",
    "CameraIntrinsics",
    "CameraPose",
    "Detection",
    "Frame",
    "OcclusionPrediction",
    "OcclusionSegmenter",
    "PersonDetector",
    "PixelBox",
    "View",
]
