"""Find and open a dataset split from a path the user gives (``--data DIR``).

``--data`` may be:

* a YOLO ``*.yaml`` file, or a COCO ``*.json`` instances file;
* a folder holding the task's YAML: for the occlusion model ``data.yaml`` or
  ``dataset.yaml``, for the detector ``detect.yaml``, ``detection.yaml`` or
  ``data.yaml`` — so the folder ``coglance sim dataset`` writes serves both models —
  or else exactly one ``*.yaml``;
* a folder holding a per-task sub-folder that is one of the above — ``occlusion/``
  (also ``occlusions``, ``segment``, ``seg``) for the occlusion model, ``detection/``
  (also ``detector``, ``detect``, ``people``) for the person detector;
* a folder with COCO files ``annotations/instances_<split>.json``,
  ``annotations/<split>.json`` or ``<split>.json``.

For occlusion data the class names must be the platform labels (``ground``,
``either``, ``both``, any order, case-insensitive); class ids are re-mapped to
:data:`coglance.labels.PLATFORM_LABELS` order.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from coglance.errors import PerceptionError
from coglance.labels import PLATFORM_LABELS
from coglance.perception.data.coco import read_coco
from coglance.perception.data.samples import LabelledSet, Task
from coglance.perception.data.yolo import read_yolo_split

__all__ = ["TASK_FOLDERS", "TASK_YAMLS", "open_dataset", "resolve_dataset"]

#: YAML names looked for first in a dataset folder, per task.
TASK_YAMLS = {
    Task.OCCLUSION: ("data.yaml", "data.yml", "dataset.yaml", "dataset.yml"),
    Task.DETECTOR: ("detect.yaml", "detect.yml", "detection.yaml", "data.yaml", "data.yml"),
}

TASK_FOLDERS = {
    Task.OCCLUSION: ("occlusion", "occlusions", "segment", "seg"),
    Task.DETECTOR: ("detection", "detector", "detect", "people"),
}


def _coco_file(folder: Path, split: str) -> Path | None:
    for p in (
        folder / "annotations" / f"instances_{split}.json",
        folder / "annotations" / f"{split}.json",
        folder / f"instances_{split}.json",
        folder / f"{split}.json",
    ):
        if p.is_file():
            return p
    return None


def resolve_dataset(path: Path, task: Task, split: str) -> tuple[str, Path]:
    """Which reader and file serve ``split`` of the dataset at ``path``.

    Returns
    -------
    tuple
        ``("yolo", yaml_path)`` or ``("coco", json_path)``.
    """
    path = Path(path)
    if path.is_file():
        if path.suffix in (".yaml", ".yml"):
            return "yolo", path
        if path.suffix == ".json":
            return "coco", path
        raise PerceptionError(f"{path}: a dataset file must be a YOLO .yaml or a COCO .json")
    if not path.is_dir():
        raise PerceptionError(f"{path}: no such dataset file or folder")
    for name in TASK_YAMLS[task]:
        if (path / name).is_file():
            return "yolo", path / name
    yamls = sorted([*path.glob("*.yaml"), *path.glob("*.yml")])
    if len(yamls) == 1:
        return "yolo", yamls[0]
    coco = _coco_file(path, split)
    if coco is not None:
        return "coco", coco
    for sub in TASK_FOLDERS[task]:
        if (path / sub).is_dir():
            return resolve_dataset(path / sub, task, split)
    if len(yamls) > 1:
        raise PerceptionError(
            f"{path}: several YAML files ({', '.join(p.name for p in yamls)}); pass the one to use"
        )
    raise PerceptionError(
        f"{path}: no dataset found for the {task.value} {split} split: expected data.yaml, "
        f"annotations/instances_{split}.json, or a sub-folder "
        f"{'/'.join(TASK_FOLDERS[task])} holding one"
    )


def open_dataset(path: Path, task: Task, split: str) -> LabelledSet:
    """Read one split for a task (see the module docstring for what ``path`` may be)."""
    kind, file = resolve_dataset(path, task, split)
    data = read_yolo_split(file, split) if kind == "yolo" else read_coco(file, split)
    if task is Task.OCCLUSION:
        data = _to_platform_labels(data)
    return data


def _to_platform_labels(data: LabelledSet) -> LabelledSet:
    wanted = [lab.value for lab in PLATFORM_LABELS]
    lower = [n.strip().lower() for n in data.class_names]
    unknown = [n for n, lo in zip(data.class_names, lower, strict=True) if lo not in wanted]
    if unknown or len(set(lower)) != len(lower):
        raise PerceptionError(
            f"{data.source}: occlusion classes must be the platform labels {wanted}; "
            f"found {list(data.class_names)}"
        )
    remap = {i: wanted.index(lo) for i, lo in enumerate(lower)}
    if all(k == v for k, v in remap.items()) and len(lower) == 3:
        return replace(data, class_names=tuple(wanted))
    images = tuple(
        replace(
            im,
            annotations=tuple(replace(a, class_id=remap[a.class_id]) for a in im.annotations),
        )
        for im in data.images
    )
    return replace(data, class_names=tuple(wanted), images=images)
