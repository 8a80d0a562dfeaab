"""Renderer and dataset-generator speed.

Prints a table: milliseconds per frame at 320×240 and 640×480 (TinyRenderer draw of the
scene alone, and a whole frame: scene, people-only pass, sensor model and ground
truth), the same for a baseline drawn in the same run (the textured ground plane
alone, what every aerial frame costs at least), and the dataset generator's
throughput on N worker processes. Wall-clock and process-CPU times are both shown:
on a shared machine the CPU time is the steadier figure.

Targets (issue 7): <= 30 ms/frame at 320×240; 2000 frames in under 5 minutes on 2 cores.

    python bench/render.py                     # 400 dataset frames
    python bench/render.py --frames 2000       # the full target run
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from coglance.mission.spec import load_mission
from coglance.sim.appearance import FrameLook, SceneLook
from coglance.sim.camera import aerial_camera
from coglance.sim.dataset import DatasetConfig, generate_dataset
from coglance.sim.layout import seeded_world
from coglance.sim.scene_render import SceneRenderer
from coglance.sim.truth import frame_truth
from coglance.sim.world import World

REPO = Path(__file__).resolve().parents[1]


def cameras(world: World, n: int, w: int, h: int) -> list:
    """Drone cameras 10 m up, 45° down, looking at occlusions from all sides."""
    occ = world.occlusions
    out = []
    for k in range(n):
        c = occ[(k * 7) % len(occ)].footprint.centroid
        yaw = (k * 137.5) % 360
        y = math.radians(yaw)
        out.append(
            aerial_camera(
                c.x - 10 * math.sin(y), c.y - 10 * math.cos(y), yaw_deg=yaw, width_px=w, height_px=h
            )
        )
    return out


def time_frames(r: SceneRenderer, world: World, cams: list, *, whole: bool) -> tuple[float, float]:
    """Median wall and CPU milliseconds per frame (medians: the machine is shared)."""
    looks = [FrameLook.sample(k) for k in range(len(cams))]
    for cam in cams[:2]:  # warm up
        r.render(cam, looks[0])
    walls, cpus = [], []
    for cam, look in zip(cams, looks, strict=True):
        w0, c0 = time.perf_counter(), time.process_time()
        if whole:
            frame_truth(world, r.render(cam, look))
        else:
            r._draw(r._scene, cam, look)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return float(np.median(walls)) * 1e3, float(np.median(cpus)) * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--frames", type=int, default=400, help="dataset frames to generate (default 400)"
    )
    ap.add_argument("--workers", type=int, default=2, help="dataset worker processes (default 2)")
    ap.add_argument("--views", type=int, default=40, help="camera poses per timing (default 40)")
    args = ap.parse_args()

    spec = load_mission(REPO / "missions" / "construction-site")
    t0 = time.perf_counter()
    world = seeded_world(spec)
    gen_ms = (time.perf_counter() - t0) * 1e3
    r = SceneRenderer()
    t0 = time.perf_counter()
    r.load(world, SceneLook.sample(spec.world.seed, spec.world.scenario))
    load_ms = (time.perf_counter() - t0) * 1e3
    ground_only = World(occluders=(), ground_bounds=world.ground_bounds)

    print(
        f"world: construction-site mission, {len(world.occluders)} occluders, "
        f"{len(world.people)} people, {len(world.distractors)} distractors; "
        f"generate {gen_ms:.0f} ms, load into TinyRenderer {load_ms:.0f} ms"
    )
    print()
    head = f"{'size':>9}  {'what (median per frame)':<42} {'wall ms':>8} {'cpu ms':>8}"
    print(f"{head}  {'cpu / baseline':>14}")
    for w, h in ((320, 240), (640, 480)):
        cams = cameras(world, args.views, w, h)
        r.load(ground_only, SceneLook.sample(spec.world.seed, spec.world.scenario))
        base = time_frames(r, ground_only, cams, whole=False)
        r.load(world, SceneLook.sample(spec.world.seed, spec.world.scenario))
        draw = time_frames(r, world, cams, whole=False)
        whole = time_frames(r, world, cams, whole=True)
        for what, (wall, cpu) in (
            ("baseline: textured ground plane only", base),
            ("scene draw (TinyRenderer)", draw),
            ("whole frame (+people pass, sensor, truth)", whole),
        ):
            print(f"{w:>4}x{h:<4}  {what:<42} {wall:8.1f} {cpu:8.1f}  {cpu / base[1]:14.2f}")
    r.close()

    out = Path(tempfile.mkdtemp(prefix="coglance-bench-ds-"))
    try:
        cfg = DatasetConfig(scenario=None, frames=args.frames, seed=0)
        t0 = time.perf_counter()
        summary = generate_dataset(cfg, out / "ds", workers=args.workers, progress=False)
        dt = time.perf_counter() - t0
        size_mb = sum(p.stat().st_size for p in (out / "ds").rglob("*") if p.is_file()) / 1e6
    finally:
        shutil.rmtree(out, ignore_errors=True)
    fps = args.frames / dt
    print()
    print(
        f"dataset: {args.frames} frames (mixed scenarios, 320x240) on {args.workers} workers: "
        f"{dt:.1f} s = {fps:.1f} frames/s; 2000 frames would take {2000 / fps / 60:.1f} min "
        f"(target < 5 min); {size_mb / args.frames * 1000:.0f} kB/frame on disk"
    )
    mix = summary["label_mix_frames"]
    print(
        "label mix of the dataset's masks: "
        + ", ".join(f"{k} {100 * v:.1f} %" for k, v in mix.items())
        + "  (paper: either 54.7 %, ground 32.2 %, both 13.1 %)"
    )
    mixw = summary["label_mix_worlds"]
    print(
        "label mix of the scenes' occluders: "
        + ", ".join(f"{k} {100 * v:.1f} %" for k, v in mixw.items())
    )
    per = summary["instances"]
    print(f"masks per frame: {sum(per.values()) / args.frames:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
