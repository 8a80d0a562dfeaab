"""Onboard perception speed: occlusion + person detection per frame through onnxruntime.

Runs both ONNX models on a 320×240 frame with a camera pose (so footprints and ground
points are georeferenced too, as on board), with 1 and 2 onnxruntime threads, each in a
fresh process that never imports PyTorch, and prints the median and p95 milliseconds
per frame (both models together: letterbox, inference, decoding, georeferencing), the
inference-only share, and the peak resident memory of that process. Target: ≤ 20 ms per
frame with 2 threads. Frames: 16 held-out simulated aerial frames (fresh scenes,
rendered before timing starts) in turn, so decoding sees real scenes;
``--synthetic-frame`` uses one drawn frame instead.

Models: ``--occlusion`` / ``--detector`` paths; else the shipped weights
(``perception/weights/*.onnx``) when they exist; else randomly initialised networks of
the default architecture exported on the spot — the output says which. Random weights
give random detections: their decoding is pinned to a fixed number of instances per
frame (``--instances``, at confidence 0) so the decode cost is that of a busy frame.

    python bench/perception.py [--frames 300] [--occlusion M.onnx] [--detector M.onnx]
                               [--sim-frames 16 | --synthetic-frame]

``--georef`` instead measures georeferencing against the simulator's truth (see
:func:`georef_table`): people's ground points and occlusion footprint IoU.

``--training`` instead measures the training cost: it draws 128 synthetic 320×240
frames (the tests' generator), trains each model for 2 epochs with 1 and 2 torch threads
(``OMP_WAIT_POLICY=PASSIVE``) and prints milliseconds per training frame in the second
epoch, with the implied time for 3000 frames × 12 epochs.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

SHIPPED = REPO / "perception" / "weights"
TARGET_MS = 20.0


def _synthetic_frame():
    from coglance.perception.types import CameraIntrinsics, CameraPose, Frame

    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    import cv2

    for _ in range(8):  # some structure, so the image is not pure noise
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        x, y = (int(v) for v in rng.integers(0, 300, 2))
        cv2.rectangle(img, (x, y % 220), (x + 40, y % 220 + 30), c, -1)
    return Frame(
        image_bgr=img,
        pose=CameraPose(east_m=0, north_m=0, up_m=10, yaw_deg=0, pitch_deg=-45),
        intrinsics=CameraIntrinsics.from_fov(width_px=320, height_px=240, hfov_deg=70),
    )


def _write_sim_frames(folder: Path, n: int) -> None:
    """Render ``n`` held-out aerial frames (fresh scenes) for the workers to cycle."""
    import cv2

    from coglance.sim.frames import held_out_frames

    for i, sf in enumerate(held_out_frames(max(1, n // 4), 4)):
        if i >= n:
            break
        cv2.imwrite(str(folder / f"{i:03d}.png"), sf.frame.image_bgr)
        pose, k = sf.frame.pose, sf.frame.intrinsics
        assert pose is not None and k is not None
        (folder / f"{i:03d}.json").write_text(
            json.dumps({"pose": pose.__dict__, "intrinsics": k.__dict__})
        )


def _frames(folder: str | None) -> list:
    """The frames the worker cycles through: rendered sim frames, or one synthetic."""
    if not folder:
        return [_synthetic_frame()]
    import cv2

    from coglance.perception.types import CameraIntrinsics, CameraPose, Frame

    out = []
    for png in sorted(Path(folder).glob("*.png")):
        d = json.loads(png.with_suffix(".json").read_text())
        out.append(
            Frame(
                image_bgr=cv2.imread(str(png)),
                pose=CameraPose(**d["pose"]),
                intrinsics=CameraIntrinsics(**d["intrinsics"]),
            )
        )
    return out


def _peak_rss_mb() -> float:
    """Peak resident memory of this process since exec (``VmHWM``; ``ru_maxrss`` would
    include the parent's peak from before the fork)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def worker(args: argparse.Namespace) -> None:
    from coglance.perception.runtime import OcclusionSegmenter, PersonDetector

    conf = 0.0 if args.random else None
    k = args.instances if args.random else 50
    kw = {"threads": args.threads, "spin": args.spin, "conf_threshold": conf, "max_det": k}
    seg = OcclusionSegmenter(args.occlusion, **kw)
    det = PersonDetector(args.detector, **kw)
    frames = _frames(args.frame_dir)
    x_occ = np.zeros((1, 3, *seg.backend.input_hw), np.float32)
    x_det = np.zeros((1, 3, *det.backend.input_hw), np.float32)
    total, infer, counts = [], [], []
    for i in range(args.warmup + args.frames):
        frame = frames[i % len(frames)]
        t0 = time.perf_counter()
        occ = seg.predict(frame)
        dets = det.predict(frame)
        t1 = time.perf_counter()
        seg.backend.session.run(None, {"images": x_occ})
        det.backend.session.run(None, {"images": x_det})
        t2 = time.perf_counter()
        if i >= args.warmup:
            total.append(1000 * (t1 - t0))
            infer.append(1000 * (t2 - t1))
            counts.append((len(occ), len(dets)))
    peak_mb = _peak_rss_mb()
    assert "torch" not in sys.modules, "the onboard runtime must not import torch"
    print(
        json.dumps(
            {
                "threads": args.threads,
                "median_ms": float(np.median(total)),
                "p95_ms": float(np.percentile(total, 95)),
                "infer_median_ms": float(np.median(infer)),
                "peak_rss_mb": peak_mb,
                "instances": [
                    float(np.mean([c[0] for c in counts])),
                    float(np.mean([c[1] for c in counts])),
                ],
            }
        )
    )


def _export_random(tmp: Path) -> tuple[Path, Path]:
    import torch

    from coglance.perception.data.samples import Task
    from coglance.perception.export import export_onnx
    from coglance.perception.model_card import ModelCard
    from coglance.perception.models.centernet import build_model
    from coglance.perception.training.checkpoint import save_checkpoint
    from coglance.perception.training.trainer import ARCHITECTURES, input_size_for

    paths = []
    for task, names in (
        (Task.OCCLUSION, ("ground", "either", "both")),
        (Task.DETECTOR, ("person", "post", "bag", "crate")),
    ):
        torch.manual_seed(0)
        net = build_model(task, names, ARCHITECTURES["nano"])
        card = ModelCard(
            task=task,
            class_names=names,
            input_hw=input_size_for(320, 240),
            architecture=ARCHITECTURES["nano"].to_dict(),
        )
        ck = tmp / f"{task.value}.pt"
        save_checkpoint(ck, {"card": card.to_dict(), "model": net.state_dict()})
        paths.append(export_onnx(ck, tmp / f"{task.value}.onnx").path)
    return paths[0], paths[1]


def train_worker(args: argparse.Namespace) -> None:
    from coglance.perception.data.samples import Task
    from coglance.perception.training.trainer import TrainConfig, train

    out = Path(args.data).parent / f"run_{args.task}_{args.threads}"
    cfg = TrainConfig(
        task=Task(args.task),
        data=Path(args.data),
        out=out,
        epochs=2,
        batch=16,
        imgsz=(320, 240),
        threads=args.threads,
    )
    hist = train(cfg, progress=False).history
    print(json.dumps({"ms_per_frame": 1000 * hist[-1]["train_time_s"] / args.n_train}))


def training_table(args: argparse.Namespace) -> None:
    import os

    from coglance.perception.data.synthetic import write_dataset

    n = 128
    print(f"training cost: nano, 320x240, batch 16, {n} synthetic frames, 2nd epoch timed")
    print(f"{'model':>10} {'threads':>7} {'ms/frame':>9} {'3000 frames x 12 epochs':>24}")
    with tempfile.TemporaryDirectory() as tmpdir:
        for task in ("occlusion", "detector"):
            data = write_dataset(
                Path(tmpdir) / task, task=task, splits={"train": n, "val": 16}, size=(320, 240)
            )
            for threads in (1, 2):
                cmd = [
                    sys.executable,
                    __file__,
                    "--train-worker",
                    "--task",
                    task,
                    "--data",
                    str(data),
                    "--threads",
                    str(threads),
                    "--n-train",
                    str(n),
                ]
                env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE"}
                out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
                ms = json.loads(out.stdout.strip().splitlines()[-1])["ms_per_frame"]
                print(f"{task:>10} {threads:>7} {ms:>9.1f} {ms * 3000 * 12 / 60000:>20.0f} min")


def _pct(values: list[float]) -> str:
    if not values:
        return "—"
    q = np.percentile(values, [25, 50, 75])
    return f"{q[1]:.3f} [{q[0]:.3f}, {q[2]:.3f}]"


def georef_table(args: argparse.Namespace) -> None:
    """Georeferencing against the simulator: ground points of people, occlusion footprints.

    On fresh held-out aerial scenes with the exact camera pose: (1) people 15–25 m from
    the camera, at least 90 % visible: the ground point of their true box and of the
    detection matching it (box IoU ≥ 0.5) vs where they stand; (2) occlusions: IoU of
    the footprint cast from the predicted mask (matched at mask IoU ≥ 0.5) with the
    footprint cast from the true mask, and of each with the object's true ENU footprint.
    """
    from coglance.labels import PlatformLabel
    from coglance.mission.scoring import footprint_overlap
    from coglance.mission.sim_wiring import truth_prediction
    from coglance.perception.decode import box_iou, mask_iou
    from coglance.perception.evaluation import _greedy_match
    from coglance.perception.georef import occlusion_footprint
    from coglance.perception.runtime import OcclusionSegmenter, PersonDetector
    from coglance.sim.frames import (
        held_out_frames,
        perception_camera,
        true_box_ground_error_m,
    )

    occ_path = args.occlusion or SHIPPED / "occlusion.onnx"
    det_path = args.detector or SHIPPED / "detector.onnx"
    seg = OcclusionSegmenter(occ_path, threads=1)
    det = PersonDetector(det_path, threads=1)
    person = det.class_names.index("person")
    truth_err, det_err = [], []
    iou_pred_truemask, iou_pred_enu, iou_truemask_enu = [], [], []
    hit_enu: dict[str, list[bool]] = {"cover": [], "screen": []}
    n_frames = 0
    for sf in held_out_frames(args.georef_scenes, 8, seed=92_000):
        n_frames += 1
        cam = perception_camera(sf.truth.camera)
        dets = det.predict(sf.frame)
        boxes = np.array([d.box.as_tuple() for d in dets]).reshape(-1, 4)
        for t in sf.truth.people:
            if not 15.0 <= t.distance_m <= 25.0 or t.visible_fraction < 0.9:
                continue
            truth_err.append(true_box_ground_error_m(t, cam))
            if len(boxes) and t.box_px is not None:
                iou = box_iou(boxes, np.array([t.box_px]))[:, 0]
                i = int(np.argmax(iou))
                if (
                    iou[i] >= 0.5
                    and dets[i].ground_point_enu is not None
                    and (int(np.argmax(dets[i].probs)) == person)
                ):
                    ge, gn = dets[i].ground_point_enu
                    det_err.append(float(np.hypot(ge - t.position_enu[0], gn - t.position_enu[1])))
        occ = seg.predict(sf.frame)
        truths = [o for o in sf.truth.occlusions if o.pixels >= 40]
        if not occ or not truths:
            continue
        pm = np.stack([o.mask for o in occ])
        tm = np.stack([o.mask for o in truths])
        match, _ = _greedy_match(mask_iou(pm, tm), 0.5)
        for i, j in enumerate(match):
            if j < 0 or occ[i].footprint_enu is None:
                continue
            t = truths[j]
            if t.label is None:
                continue
            try:  # the true mask, cast by the same rule as predictions (its true label)
                true_fp = occlusion_footprint(truth_prediction(t), cam)
            except Exception:  # a true mask above the horizon: nothing to compare
                continue
            enu = sf.world.occluder(t.occluder_id).footprint
            pred_fp = occ[i].footprint_enu
            iou_pred_truemask.append(
                pred_fp.intersection(true_fp).area / pred_fp.union(true_fp).area
            )
            iou_pred_enu.append(pred_fp.intersection(enu).area / pred_fp.union(enu).area)
            iou_truemask_enu.append(true_fp.intersection(enu).area / true_fp.union(enu).area)
            kind = "cover" if t.label is PlatformLabel.GROUND else "screen"
            hit_enu[kind].append(footprint_overlap(pred_fp, enu) >= 0.2)
    print(f"georeferencing on {n_frames} held-out aerial frames, exact pose; median [quartiles]")
    print(
        f"  people 15-25 m, >= 90 % visible, true box:      error m {_pct(truth_err)} "
        f"(n {len(truth_err)}, max {max(truth_err, default=float('nan')):.3f})"
    )
    print(
        f"  same people, matched detection (class person): error m {_pct(det_err)} "
        f"(n {len(det_err)}, max {max(det_err, default=float('nan')):.3f})"
    )
    print(
        f"  footprint IoU predicted mask vs true mask:      {_pct(iou_pred_truemask)} "
        f"(n {len(iou_pred_truemask)})"
    )
    print(f"  footprint IoU predicted mask vs object's ENU footprint: {_pct(iou_pred_enu)}")
    print(f"  footprint IoU true mask vs object's ENU footprint:      {_pct(iou_truemask_enu)}")
    for kind, hits in sorted(hit_enu.items()):
        print(
            f"  predicted footprint overlaps the object's by >= 0.2 (of the smaller), "
            f"{kind}s (label {'ground' if kind == 'cover' else 'either/both'}): "
            f"{np.mean(hits):.2f} (n {len(hits)})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--occlusion", type=Path)
    ap.add_argument("--detector", type=Path)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument(
        "--instances", type=int, default=8, help="decoded per model per frame (random weights)"
    )
    ap.add_argument("--spin", action="store_true", help="let onnxruntime threads busy-wait")
    ap.add_argument(
        "--sim-frames", type=int, default=16, help="held-out simulated frames to cycle (16)"
    )
    ap.add_argument(
        "--synthetic-frame", action="store_true", help="one synthetic frame instead of sim ones"
    )
    ap.add_argument("--frame-dir", help=argparse.SUPPRESS)
    ap.add_argument("--training", action="store_true", help="measure training cost instead")
    ap.add_argument(
        "--georef", action="store_true", help="georeferencing error and footprint IoU instead"
    )
    ap.add_argument("--georef-scenes", type=int, default=12, help="held-out scenes (12)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--train-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--task", help=argparse.SUPPRESS)
    ap.add_argument("--data", help=argparse.SUPPRESS)
    ap.add_argument("--n-train", type=int, default=128, help=argparse.SUPPRESS)
    ap.add_argument("--random", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args)
        return
    if args.train_worker:
        train_worker(args)
        return
    if args.training:
        training_table(args)
        return
    if args.georef:
        georef_table(args)
        return
    with tempfile.TemporaryDirectory() as tmpdir:
        random = False
        occ, det = args.occlusion, args.detector
        if occ is None and det is None and (SHIPPED / "occlusion.onnx").is_file():
            occ, det = SHIPPED / "occlusion.onnx", SHIPPED / "detector.onnx"
            source = "shipped weights"
        elif occ is None or det is None:
            occ, det = _export_random(Path(tmpdir))
            random = True
            source = (
                "RANDOMLY INITIALISED nano networks (no trained weights yet); decoding pinned "
                f"to {args.instances} instances per model per frame"
            )
        else:
            source = f"{occ} + {det}"
        frame_dir = None
        if not args.synthetic_frame:
            frame_dir = Path(tmpdir) / "frames"
            frame_dir.mkdir()
            _write_sim_frames(frame_dir, args.sim_frames)
        rows = []
        for threads in (1, 2):
            cmd = (
                [
                    sys.executable,
                    __file__,
                    "--worker",
                    "--threads",
                    str(threads),
                    "--occlusion",
                    str(occ),
                    "--detector",
                    str(det),
                    "--frames",
                    str(args.frames),
                    "--warmup",
                    str(args.warmup),
                    "--instances",
                    str(args.instances),
                ]
                + (["--random"] if random else [])
                + (["--spin"] if args.spin else [])
                + (["--frame-dir", str(frame_dir)] if frame_dir else [])
            )
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
    print(f"models: {source}")
    what = (
        "one synthetic frame"
        if frame_dir is None
        else f"{args.sim_frames} held-out simulated aerial frames in turn"
    )
    print(
        f"frames 320x240 ({what}), {args.frames} frames after {args.warmup} warm-up, per "
        f"frame = occlusion + detection, onnxruntime thread spinning "
        f"{'on' if args.spin else 'off'}"
    )
    head = ("threads", "median ms", "p95 ms", "infer ms", "peak RSS MB", "vs 20 ms")
    print(" ".join(f"{h:>{w}}" for h, w in zip(head, (7, 10, 8, 9, 12, 9), strict=True)))
    for r in rows:
        print(
            f"{r['threads']:>7} {r['median_ms']:>10.2f} {r['p95_ms']:>8.2f} "
            f"{r['infer_median_ms']:>9.2f} {r['peak_rss_mb']:>12.1f} "
            f"{r['median_ms'] / TARGET_MS:>8.2f}x"
        )
    print(f"2 threads / 1 thread (median): {rows[1]['median_ms'] / rows[0]['median_ms']:.2f}")


if __name__ == "__main__":
    main()
