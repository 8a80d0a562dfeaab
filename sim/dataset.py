"""Dataset generator: many seeded scenes, rendered from drone (and robot) viewpoints.

Each *scene* is a world generated in its own small site (a rotated rectangle of
roughly 40–70 m a side) with its own appearance; it is rendered from
``frames_per_scene`` camera poses that look at its occluders and people. Scenes, not
frames, are split between train/val/test, so no scene is shared across splits. Scenes
are rendered in parallel, one process per CPU core (each with its own pybullet
client); the output is byte-identical for a seed whatever the number of workers.

Layout of ``DIR`` (``NAME`` = ``<scene>_<frame>``):

``images/{train,val,test}/NAME.png``
    RGB frames.
``labels/{split}/NAME.txt``
    YOLO segmentation of the occlusions, classes ``0 ground``, ``1 either``, ``2 both``.
``labels_detect/{split}/NAME.txt``
    YOLO detection boxes (visible part), classes ``0 person``, ``1 distractor``.
``annotations/instances_{split}.json``
    COCO instances of the occlusions (categories ``1 ground``, ``2 either``, ``3 both``).
``meta/{split}/NAME.json``
    Per frame: scene id and seed, view, camera intrinsics and ENU pose, appearance, every
    occluder in view (ground truth, pixels, box, ENU footprint) and every person and
    distractor in view (visible fraction, boxes, ENU position).
``scenes/SCENE.json``
    The whole world of a scene in ENU.
``dataset.yaml``, ``detect.yaml``, ``summary.json``
    Ultralytics data files and counts (label mix, frames and scenes per split).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from shapely.affinity import rotate
from shapely.geometry import Point, box

from coglance.errors import SimulationError
from coglance.fleet.geo import Geofence
from coglance.labels import PLATFORM_LABELS
from coglance.sim.appearance import FrameLook, SceneLook
from coglance.sim.camera import Camera, aerial_camera, ground_camera
from coglance.sim.formats import (
    CocoBuilder,
    join_pieces,
    mask_polygons,
    yolo_box_line,
    yolo_polygon_line,
)
from coglance.sim.layout import seeded_world
from coglance.sim.scene_render import Rendered, shared_renderer
from coglance.sim.truth import FrameTruth, OccluderView, frame_truth
from coglance.sim.world import World
from coglance.world import Scenario

__all__ = [
    "DETECT_CLASSES",
    "SCENE_PEOPLE_PER_HA",
    "SPLITS",
    "DatasetConfig",
    "SceneJob",
    "generate_dataset",
    "mask_pieces",
    "plan_scenes",
    "scene_frames",
]

SPLITS = ("train", "val", "test")
#: YOLO detection classes, index = class id.
DETECT_CLASSES = ("person", "distractor")
_REF_AREA = 320 * 240
#: People per hectare in dataset scenes (three times a mission world's, so that the
#: detector sees enough of them).
SCENE_PEOPLE_PER_HA = 30.0


@dataclass(frozen=True, kw_only=True)
class DatasetConfig:
    """What to generate.

    Parameters
    ----------
    scenario
        One scenario for every scene, or ``None`` to alternate construction and brush.
    frames
        Total number of frames.
    seed
        Master seed; scene seeds are derived from it.
    width_px, height_px
        Image size (the drone camera's intrinsics are scaled to it).
    frames_per_scene
        Frames rendered from each scene.
    ground_fraction
        Share of frames taken from the ground robot's camera instead of the drone's.
    split
        Train/val/test shares of the *scenes*.
    min_mask_px, min_box_px
        Smallest occlusion mask and visible person/distractor written as a label;
        default 40 and 12 pixels at 320×240, scaled with the image area.
    people_per_ha
        People per hectare in each scene (distractors and occluders keep the
        scenario's densities); more people give a person detector more examples per
        frame.
    """

    scenario: Scenario | None
    frames: int
    seed: int
    width_px: int = 320
    height_px: int = 240
    frames_per_scene: int = 16
    ground_fraction: float = 0.0
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    min_mask_px: int | None = None
    min_box_px: int | None = None
    people_per_ha: float = SCENE_PEOPLE_PER_HA

    def __post_init__(self) -> None:
        if not 0.0 < self.people_per_ha <= 1000.0:
            raise SimulationError(f"people_per_ha must be in (0, 1000], got {self.people_per_ha}")
        if self.frames < 1:
            raise SimulationError(f"frames must be >= 1, got {self.frames}")
        if not 1 <= self.frames_per_scene <= 1000:
            raise SimulationError(
                f"frames_per_scene must be in 1..1000, got {self.frames_per_scene}"
            )
        if not 0.0 <= self.ground_fraction <= 1.0:
            raise SimulationError(f"ground_fraction must be in [0, 1], got {self.ground_fraction}")
        if (
            len(self.split) != 3
            or min(self.split) < 0
            or not math.isclose(sum(self.split), 1.0, abs_tol=1e-6)
        ):
            raise SimulationError(f"split must be three shares >= 0 summing to 1, got {self.split}")
        for k in ("width_px", "height_px"):
            v = getattr(self, k)
            if not 32 <= v <= 4096:
                raise SimulationError(f"{k} must be in 32..4096, got {v}")
        scale = self.width_px * self.height_px / _REF_AREA
        if self.min_mask_px is None:
            object.__setattr__(self, "min_mask_px", max(4, round(40 * scale)))
        if self.min_box_px is None:
            object.__setattr__(self, "min_box_px", max(2, round(12 * scale)))

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": "mixed" if self.scenario is None else self.scenario.value,
            "frames": self.frames,
            "seed": self.seed,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "frames_per_scene": self.frames_per_scene,
            "ground_fraction": self.ground_fraction,
            "split": list(self.split),
            "min_mask_px": self.min_mask_px,
            "min_box_px": self.min_box_px,
            "people_per_ha": self.people_per_ha,
        }


@dataclass(frozen=True, kw_only=True)
class SceneJob:
    """One scene to render: its index, seed, scenario, frame count, split, people density."""

    index: int
    seed: int
    scenario: Scenario
    frames: int
    split: str
    people_per_ha: float = SCENE_PEOPLE_PER_HA

    @property
    def scene_id(self) -> str:
        return f"s{self.index:05d}"


def plan_scenes(cfg: DatasetConfig) -> list[SceneJob]:
    """The scenes of a dataset, with splits assigned by scene (deterministic in the seed)."""
    n = math.ceil(cfg.frames / cfg.frames_per_scene)
    seeds = np.random.SeedSequence(cfg.seed).generate_state(n, dtype=np.uint32)
    order = np.random.default_rng([cfg.seed, 1]).permutation(n)
    n_val = round(n * cfg.split[1])
    n_test = round(n * cfg.split[2])
    if n >= 3:  # every non-zero share gets at least one scene
        n_val = max(n_val, 1 if cfg.split[1] > 0 else 0)
        n_test = max(n_test, 1 if cfg.split[2] > 0 else 0)
    split_of = {}
    for rank, i in enumerate(order):
        split_of[int(i)] = "val" if rank < n_val else "test" if rank < n_val + n_test else "train"
    jobs = []
    for i in range(n):
        frames = cfg.frames_per_scene if i < n - 1 else cfg.frames - cfg.frames_per_scene * (n - 1)
        scenario = cfg.scenario or (Scenario.CONSTRUCTION if i % 2 == 0 else Scenario.BRUSH)
        jobs.append(
            SceneJob(
                index=i,
                seed=int(seeds[i]),
                scenario=scenario,
                frames=frames,
                split=split_of[i],
                people_per_ha=cfg.people_per_ha,
            )
        )
    return jobs


def scene_world(job: SceneJob) -> World:
    """The world of a dataset scene: a seeded, rotated rectangular site around the origin."""
    rng = np.random.default_rng([job.seed, 11])
    w, h = float(rng.uniform(40, 70)), float(rng.uniform(35, 60))
    site = rotate(box(-w / 2, -h / 2, w / 2, h / 2), float(rng.uniform(0, 90)), origin=(0, 0))
    fence = Geofence(inclusion_polygons=(site,))  # type: ignore[arg-type]
    return seeded_world(
        fence=fence, scenario=job.scenario, seed=job.seed, people_per_ha=job.people_per_ha
    )


def _aerial_pose(world: World, rng: np.random.Generator, cfg: DatasetConfig) -> Camera:
    target = _target(world, rng)
    yaw = float(rng.uniform(0, 360))
    alt = float(rng.uniform(8.5, 12.0))
    pitch = float(rng.uniform(-52.0, -38.0))
    back = alt / math.tan(math.radians(-pitch))
    y = math.radians(yaw)
    e = target[0] - back * math.sin(y) + float(rng.normal(0, 1.0))
    n = target[1] - back * math.cos(y) + float(rng.normal(0, 1.0))
    return aerial_camera(
        e,
        n,
        alt_m=alt,
        yaw_deg=yaw,
        pitch_deg=pitch,
        roll_deg=float(rng.normal(0, 2.0)),
        width_px=cfg.width_px,
        height_px=cfg.height_px,
    )


def _ground_pose(world: World, rng: np.random.Generator, cfg: DatasetConfig) -> Camera:
    blocked = world.obstacles().buffered(0.45).union()
    for _ in range(40):
        target = _target(world, rng)
        d = float(rng.uniform(2.0, 9.0))
        a = float(rng.uniform(0, 2 * math.pi))
        e, n = target[0] + d * math.cos(a), target[1] + d * math.sin(a)
        if not blocked.contains(Point(e, n)):
            break
    yaw = math.degrees(math.atan2(target[0] - e, target[1] - n)) + float(rng.normal(0, 8.0))
    return ground_camera(
        e,
        n,
        height_m=float(rng.uniform(0.45, 0.6)),
        yaw_deg=yaw,
        pitch_deg=float(rng.uniform(-8.0, 4.0)),
        roll_deg=float(rng.normal(0, 1.5)),
        width_px=cfg.width_px,
        height_px=cfg.height_px,
    )


def _target(world: World, rng: np.random.Generator) -> tuple[float, float]:
    """A ground point to look at: mostly an occlusion or a person, sometimes anywhere."""
    things = [o.footprint.centroid for o in world.occlusions] + [
        Point(p.east_m, p.north_m) for p in world.people
    ]
    if things and rng.random() < 0.8:
        c = things[int(rng.integers(len(things)))]
        return float(c.x) + float(rng.normal(0, 1.5)), float(c.y) + float(rng.normal(0, 1.5))
    x0, y0, x1, y1 = world.fence.region.bounds if world.fence is not None else (-20, -20, 20, 20)
    return float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))


@dataclass(frozen=True)
class SceneFrame:
    """One frame of a scene: its name, view, render, ground truth and metadata."""

    name: str
    view: str
    frame: Rendered
    truth: FrameTruth
    meta: dict[str, Any] = field(repr=False)


def scene_frames(
    job: SceneJob, cfg: DatasetConfig, world: World | None = None
) -> Iterator[SceneFrame]:
    """Load one scene into this process's renderer and render its frames.

    ``world`` defaults to :func:`scene_world` of the job.
    """
    world = world if world is not None else scene_world(job)
    look = SceneLook.sample(job.seed, job.scenario)
    renderer = shared_renderer()
    renderer.load(world, look)
    rng = np.random.default_rng([job.seed, 22])
    for k in range(job.frames):
        ground = bool(rng.random() < cfg.ground_fraction)
        camera = _ground_pose(world, rng, cfg) if ground else _aerial_pose(world, rng, cfg)
        frame_seed = int(rng.integers(2**31 - 1))
        flook = FrameLook.sample(frame_seed)
        rendered = renderer.render(camera, flook)
        truth = frame_truth(world, rendered)
        name = f"{job.scene_id}_{k:03d}"
        view = "ground" if ground else "aerial"
        yield SceneFrame(
            name,
            view,
            rendered,
            truth,
            _meta(job, world, name, view, frame_seed, look, flook, truth),
        )


def _meta(
    job: SceneJob,
    world: World,
    name: str,
    view: str,
    frame_seed: int,
    look: SceneLook,
    flook: FrameLook,
    truth: FrameTruth,
) -> dict[str, Any]:
    occ = []
    for o in truth.occluders:
        d = o.to_json()
        w = world.occluder(o.occluder_id)
        d.update(footprint_enu=w.to_json()["footprint_enu"], height_m=round(w.height_m, 3))
        occ.append(d)
    return {
        "image": f"images/{job.split}/{name}.png",
        "scene": job.scene_id,
        "scene_seed": job.seed,
        "scenario": job.scenario.value,
        "split": job.split,
        "view": view,
        "frame_seed": frame_seed,
        "camera": truth.camera.to_json(),
        "scene_look": look.to_json(),
        "frame_look": flook.to_json(),
        "occluders": occ,
        "targets": [t.to_json() for t in truth.targets],
    }


def _write_scene(job: SceneJob, cfg: DatasetConfig, out: str) -> dict[str, Any]:
    """Worker: render a scene, write its files, return what the COCO files and summary need."""
    root = Path(out)
    frames = []
    world = scene_world(job)
    for sf in scene_frames(job, cfg, world):
        img = root / "images" / job.split / f"{sf.name}.png"
        if not cv2.imwrite(str(img), cv2.cvtColor(sf.frame.rgb, cv2.COLOR_RGB2BGR)):
            raise SimulationError(f"cannot write {img}")
        seg_lines, det_lines, instances = [], [], []
        w, h = cfg.width_px, cfg.height_px
        for o in sf.truth.occlusions:
            if o.pixels < (cfg.min_mask_px or 0) or o.label is None:
                continue
            pieces = mask_pieces(o, cfg)
            if not pieces:
                continue
            cls = PLATFORM_LABELS.index(o.label)
            seg_lines.append(yolo_polygon_line(cls, join_pieces(pieces), w, h))
            instances.append(
                {
                    "category_id": cls + 1,
                    "pieces": [p.round(2).tolist() for p in pieces],
                    "area_px": o.pixels,
                    "box_px": list(o.box_px),
                    "occluder_id": o.occluder_id,
                }
            )
        for t in sf.truth.targets:
            if t.box_px is None or t.visible_px < (cfg.min_box_px or 0):
                continue
            det_lines.append(yolo_box_line(DETECT_CLASSES.index(t.category), t.box_px, w, h))
        _text(root / "labels" / job.split / f"{sf.name}.txt", seg_lines)
        _text(root / "labels_detect" / job.split / f"{sf.name}.txt", det_lines)
        (root / "meta" / job.split / f"{sf.name}.json").write_text(json.dumps(sf.meta) + "\n")
        frames.append(
            {
                "name": sf.name,
                "view": sf.view,
                "instances": instances,
                "targets": len(det_lines),
                "people_visible": sum(
                    1
                    for t in sf.truth.people
                    if t.box_px is not None and t.visible_px >= (cfg.min_box_px or 0)
                ),
            }
        )
    world_json = world.to_json()
    (root / "scenes" / f"{job.scene_id}.json").write_text(json.dumps(world_json) + "\n")
    return {"index": job.index, "frames": frames, "world_labels": world_json["label_counts"]}


def mask_pieces(view: OccluderView, cfg: DatasetConfig) -> list[np.ndarray]:
    """Polygons of a visible mask, pieces below a quarter of ``min_mask_px`` dropped.

    Works on the mask's box (plus a pixel): the whole frame would be slower.
    """
    x0, y0, x1, y1 = (int(v) for v in view.box_px)
    c0, r0 = max(0, x0 - 1), max(0, y0 - 1)
    crop = view.mask[r0 : y1 + 1, c0 : x1 + 1]
    pieces = mask_polygons(crop, min_area_px=max(3, (cfg.min_mask_px or 0) // 4))
    return [p + np.array([c0, r0], dtype=float) for p in pieces]


def _text(path: Path, lines: list[str]) -> None:
    path.write_text("".join(line + "\n" for line in lines))


def _init_worker() -> None:
    cv2.setNumThreads(1)


def generate_dataset(
    cfg: DatasetConfig,
    out_dir: Path,
    *,
    workers: int | None = None,
    progress: bool = True,
    on_scene: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Render the dataset into ``out_dir`` (see the module docstring); return the summary.

    Parameters
    ----------
    workers
        Processes to render with; default one per CPU core. ``1`` renders in this
        process.
    progress
        Show a progress bar (frames) on stderr.
    on_scene
        Called with the number of frames after each scene completes.
    """
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise SimulationError(f"output directory {out} is not empty; pick a new one")
    for sub in ("images", "labels", "labels_detect", "meta"):
        for s in SPLITS:
            (out / sub / s).mkdir(parents=True, exist_ok=True)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    (out / "annotations").mkdir(parents=True, exist_ok=True)
    jobs = plan_scenes(cfg)
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    from tqdm import tqdm

    bar = tqdm(total=cfg.frames, unit="frame", disable=not progress, desc="rendering")
    results: list[dict[str, Any]] = []
    try:
        if n_workers == 1:
            _init_worker()
            for job in jobs:
                results.append(_write_scene(job, cfg, str(out)))
                bar.update(job.frames)
                if on_scene:
                    on_scene(job.frames)
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(n_workers, initializer=_init_worker) as pool:
                for res in pool.imap_unordered(_star, [(j, cfg, str(out)) for j in jobs]):
                    results.append(res)
                    n = len(res["frames"])
                    bar.update(n)
                    if on_scene:
                        on_scene(n)
    finally:
        bar.close()
    results.sort(key=lambda r: r["index"])
    return _finish(cfg, out, jobs, results)


def _star(args: tuple[SceneJob, DatasetConfig, str]) -> dict[str, Any]:
    return _write_scene(*args)


def _finish(
    cfg: DatasetConfig, out: Path, jobs: list[SceneJob], results: list[dict[str, Any]]
) -> dict[str, Any]:
    names = [lab.value for lab in PLATFORM_LABELS]
    cocos = {
        s: CocoBuilder(names, description=f"Co-GLANCE simulated occlusions ({s})") for s in SPLITS
    }
    per_split: dict[str, dict[str, Any]] = {
        s: {
            "scenes": 0,
            "frames": 0,
            "instances": dict.fromkeys(names, 0),
            "boxes": 0,
            "people_visible": 0,
        }
        for s in SPLITS
    }
    world_labels = dict.fromkeys(names, 0)
    for job, res in zip(jobs, results, strict=True):
        split = per_split[job.split]
        split["scenes"] += 1
        for lab, c in res["world_labels"].items():
            world_labels[lab] += c
        for f in res["frames"]:
            split["frames"] += 1
            split["boxes"] += f["targets"]
            split["people_visible"] += f["people_visible"]
            image_id = cocos[job.split].add_image(
                f"images/{job.split}/{f['name']}.png",
                cfg.width_px,
                cfg.height_px,
                scene=job.scene_id,
                view=f["view"],
            )
            for inst in f["instances"]:
                split["instances"][names[inst["category_id"] - 1]] += 1
                cocos[job.split].add_instance(
                    image_id,
                    inst["category_id"],
                    [np.asarray(p) for p in inst["pieces"]],
                    area_px=inst["area_px"],
                    box_px=inst["box_px"],
                    occluder_id=inst["occluder_id"],
                )
    for s, coco in cocos.items():
        (out / "annotations" / f"instances_{s}.json").write_text(json.dumps(coco.document()) + "\n")
    total = {lab: sum(per_split[s]["instances"][lab] for s in SPLITS) for lab in names}
    n_inst = sum(total.values())
    summary = {
        "config": cfg.to_json(),
        "splits": per_split,
        "label_mix_frames": {
            lab: round(c / n_inst, 4) if n_inst else 0.0 for lab, c in total.items()
        },
        "label_mix_worlds": {
            lab: round(c / max(1, sum(world_labels.values())), 4) for lab, c in world_labels.items()
        },
        "instances": total,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _yaml(out / "dataset.yaml", names, "labels")
    _yaml(out / "detect.yaml", list(DETECT_CLASSES), "labels_detect")
    return summary


def _yaml(path: Path, names: list[str], labels: str) -> None:
    # ``labels`` and ``metadata`` are our keys (perception.data reads them; Ultralytics
    # ignores keys it does not know and always looks in labels/).
    lines = [
        f"# Ultralytics data file; labels are under {labels}/ (Ultralytics looks in labels/,",
        "# so for detection copy or link labels_detect/ to labels/ in a copy of this folder)."
        if labels != "labels"
        else "# YOLO segmentation of occlusions; COCO instances in annotations/.",
        "path: .",
        "train: images/train",
        "val: images/val",
        "test: images/test",
        f"labels: {labels}",
        "metadata: meta",
        "names:",
        *(f"  {i}: {n}" for i, n in enumerate(names)),
    ]
    path.write_text("\n".join(lines) + "\n")
