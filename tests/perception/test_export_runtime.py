"""Export to ONNX, and the onboard runtime running the exported models."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest

from coglance.errors import PerceptionError
from coglance.labels import PlatformLabel
from coglance.perception.data import Task, open_dataset
from coglance.perception.decode import mask_iou
from coglance.perception.export import export_onnx
from coglance.perception.model_card import ONNX_METADATA_KEY, ModelCard
from coglance.perception.predictors import load_model
from coglance.perception.runtime import OcclusionSegmenter, PersonDetector, open_backend
from coglance.perception.training.trainer import TrainResult
from coglance.perception.types import CameraIntrinsics, CameraPose, Frame

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def occ_onnx(trained_occ: TrainResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_onnx(trained_occ.best, tmp_path_factory.mktemp("onnx") / "occ.onnx").path


@pytest.fixture(scope="module")
def det_onnx(trained_det: TrainResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_onnx(trained_det.best, tmp_path_factory.mktemp("onnx") / "det.onnx").path


def test_export_carries_the_model_card(occ_onnx: Path, trained_occ: TrainResult) -> None:
    meta = {p.key: p.value for p in onnx.load(str(occ_onnx)).metadata_props}
    card = ModelCard.from_json(meta[ONNX_METADATA_KEY])
    assert card.task is Task.OCCLUSION and card.class_names == ("ground", "either", "both")
    assert card.input_hw == (96, 128)
    assert occ_onnx.stat().st_size < 10 * 1024 * 1024


def test_export_refuses_when_onnx_and_torch_disagree(
    trained_occ: TrainResult, tmp_path: Path
) -> None:
    # Float32 kernels differ in rounding, so a zero tolerance must fail the check …
    with pytest.raises(PerceptionError, match="disagree"):
        export_onnx(trained_occ.best, tmp_path / "m.onnx", tolerance=0.0)
    assert not (tmp_path / "m.onnx").exists()  # … and then nothing is written
    rep = export_onnx(trained_occ.best, tmp_path / "m.onnx")
    assert max(rep.max_abs_diff.values()) < 1e-2
    with pytest.raises(PerceptionError, match="not a readable PyTorch checkpoint"):
        export_onnx(tmp_path / "m.onnx", tmp_path / "x.onnx")


def test_onnx_predictions_match_the_checkpoint(
    occ_onnx: Path, trained_occ: TrainResult, occ_data: Path
) -> None:
    pt = load_model(trained_occ.best)
    ox = load_model(occ_onnx, threads=1)
    assert (pt.kind, ox.kind) == ("checkpoint", "onnx")
    assert ox.conf_threshold == pt.conf_threshold and ox.class_names == pt.class_names
    n = 0
    for item in open_dataset(occ_data, Task.OCCLUSION, "test").images[:6]:
        img = item.load().image_bgr
        a = pt.predict_raw(img, threshold=pt.conf_threshold)
        b = ox.predict_raw(img, threshold=pt.conf_threshold)
        assert len(a) == len(b)
        if len(a):
            assert np.abs(a.scores - b.scores).max() < 1e-4
            assert np.abs(a.probs - b.probs).max() < 1e-4
            assert np.diag(mask_iou(a.masks, b.masks)).min() > 0.98
            n += len(a)
    assert n > 0


def frame_of(img: np.ndarray) -> Frame:
    h, w = img.shape[:2]
    return Frame(
        image_bgr=img,
        pose=CameraPose(east_m=3.0, north_m=4.0, up_m=10.0, yaw_deg=45.0, pitch_deg=-50.0),
        intrinsics=CameraIntrinsics.from_fov(width_px=w, height_px=h, hfov_deg=70.0),
        time_s=1.5,
    )


def test_segmenter_gives_georeferenced_occlusions(occ_onnx: Path, occ_data: Path) -> None:
    seg = OcclusionSegmenter(occ_onnx, threads=1)
    img = open_dataset(occ_data, Task.OCCLUSION, "test").images[0].load().image_bgr
    preds = seg.predict(frame_of(img))
    assert preds
    for p in preds:
        assert p.mask.shape == img.shape[:2] and p.mask.any()
        assert isinstance(p.label, PlatformLabel) and p.probs.shape == (3,)
        assert p.confidence >= seg.conf_threshold
        assert p.footprint_enu is not None and p.footprint_enu.area > 0
    plain = seg.predict(Frame(image_bgr=img))
    assert len(plain) == len(preds) and all(p.footprint_enu is None for p in plain)


def test_detector_gives_ground_points(det_onnx: Path, det_data: Path) -> None:
    det = PersonDetector(det_onnx, threads=2, conf_threshold=0.1)
    img = open_dataset(det_data, Task.DETECTOR, "test").images[0].load(with_masks=False).image_bgr
    dets = det.predict(frame_of(img))
    assert dets and det.class_names == ("person", "post", "crate")
    for d in dets:
        assert d.ground_point_enu is not None
        assert 0.0 <= d.prob_of("person") <= 1.0


def test_wrong_model_for_the_task_is_refused(
    occ_onnx: Path, det_onnx: Path, tmp_path: Path
) -> None:
    with pytest.raises(PerceptionError, match="is a occlusion model, not a detector"):
        PersonDetector(occ_onnx)
    with pytest.raises(PerceptionError, match="no such model file"):
        OcclusionSegmenter(tmp_path / "none.onnx")
    with pytest.raises(PerceptionError, match="threads"):
        open_backend(det_onnx, threads=0)


def test_the_runtime_never_imports_torch(occ_onnx: Path, det_onnx: Path) -> None:
    code = f"""
import sys, numpy as np
from coglance.perception.runtime import OcclusionSegmenter, PersonDetector
from coglance.perception.types import Frame
f = Frame(image_bgr=np.full((96, 128, 3), 90, np.uint8))
OcclusionSegmenter({str(occ_onnx)!r}, threads=1).predict(f)
PersonDetector({str(det_onnx)!r}, threads=1).predict(f)
print("torch" in sys.modules)
"""
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"},
    )
    assert json.loads(out.stdout.strip().lower()) is False
