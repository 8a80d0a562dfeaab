"""Dataset readers: Ultralytics YOLO layout, COCO instances, per-frame metadata."""

from coglance.perception.data.discover import open_dataset, resolve_dataset
from coglance.perception.data.metadata import FrameMetadata, parse_metadata, read_metadata
from coglance.perception.data.samples import Annotation, LabelledImage, LabelledSet, Sample, Task

__all__ = [
    "Annotation",
    "FrameMetadata",
    "LabelledImage",
    "LabelledSet",
    "Sample",
    "Task",
    "open_dataset",
    "parse_metadata",
    "read_metadata",
    "resolve_dataset",
]
