"""The Grounding DINO + SAM 2 adapter: weight discovery, and a run on tiny random models.

The tiny checkpoints are built here from ``transformers`` configs with random weights
(no download), saved in the Hugging Face layout and loaded back by the adapter, so the
loading, tokenisation, box and mask code paths run for real. Skipped when the optional
``transformers`` dependency is not installed.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest

from coglance.perception.teacher.errors import SegmenterUnavailable
from coglance.perception.teacher.grounded_sam2 import find_checkpoints
from coglance.perception.teacher.segmenter import OpenVocabSegmenter
from tests.perception.teacher.scripted import scene_image


def fake_checkpoint(d: Path, model_type: str, weights: bool = True) -> Path:
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"model_type": model_type}))
    if weights:
        (d / "model.safetensors").write_bytes(b"")
    return d


def test_missing_weights_directory_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(SegmenterUnavailable, match="does not exist"):
        find_checkpoints(tmp_path / "nope")


def test_checkpoints_are_found_by_model_type(tmp_path) -> None:
    gd = fake_checkpoint(tmp_path / "grounding-dino-base", "grounding-dino")
    with pytest.raises(SegmenterUnavailable, match="no SAM 2 checkpoint"):
        find_checkpoints(tmp_path)
    sam = fake_checkpoint(tmp_path / "anything", "sam2")
    assert find_checkpoints(tmp_path) == (gd, sam)
    fake_checkpoint(tmp_path / "other-sam", "sam2")
    with pytest.raises(SegmenterUnavailable, match="several SAM 2"):
        find_checkpoints(tmp_path)


def test_a_checkpoint_without_weights_is_reported(tmp_path) -> None:
    fake_checkpoint(tmp_path / "gd", "grounding-dino", weights=False)
    fake_checkpoint(tmp_path / "sam", "sam2")
    with pytest.raises(SegmenterUnavailable, match="no weights"):
        find_checkpoints(tmp_path)


WORDS = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "tree", "canopy", "concrete", "wall"]


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    pytest.importorskip("transformers")
    import torch
    from transformers import (
        BertConfig,
        BertTokenizerFast,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoProcessor,
        Sam2Config,
        Sam2HieraDetConfig,
        Sam2MaskDecoderConfig,
        Sam2Model,
        Sam2PromptEncoderConfig,
        Sam2VisionConfig,
        SwinConfig,
    )
    from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
        GroundingDinoImageProcessorPil,
    )

    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("weights")
    tok = BertTokenizerFast(vocab={w: i for i, w in enumerate(WORDS)}, do_lower_case=True)
    dino_cfg = GroundingDinoConfig(
        backbone_config=SwinConfig(
            embed_dim=16,
            depths=[1, 1, 1, 1],
            num_heads=[1, 1, 1, 1],
            window_size=4,
            image_size=64,
            out_features=["stage2", "stage3", "stage4"],
        ),
        text_config=BertConfig(
            vocab_size=len(WORDS),
            hidden_size=32,
            num_hidden_layers=1,
            num_attention_heads=2,
            intermediate_size=32,
            max_position_embeddings=64,
        ),
        d_model=32,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=32,
        decoder_ffn_dim=32,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        num_queries=12,
        max_text_len=32,
    )
    GroundingDinoForObjectDetection(dino_cfg).save_pretrained(root / "grounding-dino")
    GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessorPil(
            size={"shortest_edge": 64, "longest_edge": 96}
        ),
        tokenizer=tok,
    ).save_pretrained(root / "grounding-dino")
    vision = Sam2VisionConfig(
        backbone_config=Sam2HieraDetConfig(
            hidden_size=16,
            num_attention_heads=1,
            image_size=[128, 128],
            blocks_per_stage=[1, 1, 2, 1],
            embed_dim_per_stage=[16, 32, 64, 128],
            num_attention_heads_per_stage=[1, 1, 1, 1],
            window_size_per_stage=[4, 4, 4, 4],
            global_attention_blocks=[3],
            window_positional_embedding_background_size=[4, 4],
        ),
        backbone_channel_list=[128, 64, 32, 16],
        backbone_feature_sizes=[[32, 32], [16, 16], [8, 8]],
        fpn_hidden_size=32,
    )
    sam_cfg = Sam2Config(
        vision_config=vision,
        prompt_encoder_config=Sam2PromptEncoderConfig(
            hidden_size=32, image_size=128, patch_size=16
        ),
        mask_decoder_config=Sam2MaskDecoderConfig(
            hidden_size=32, mlp_dim=32, num_attention_heads=2, iou_head_hidden_dim=32
        ),
    )
    Sam2Model(sam_cfg).save_pretrained(root / "sam2")
    (root / "sam2" / "preprocessor_config.json").write_text(
        json.dumps({"size": {"height": 128, "width": 128}})
    )
    return root


@pytest.fixture
def no_network(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the segmenter tried to open a network connection")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)


def test_tiny_checkpoints_load_offline_and_segment(tiny_weights, no_network) -> None:
    from coglance.perception.teacher.grounded_sam2 import GroundedSam2Segmenter

    seg = GroundedSam2Segmenter(
        tiny_weights,
        device="cpu",
        box_threshold=0.0,
        text_threshold=0.0,
        keywords_per_call=1,
        max_boxes_per_call=5,
    )
    assert isinstance(seg, OpenVocabSegmenter)
    assert seg._sam_size == 128  # read from the checkpoint's preprocessor config
    img = scene_image()
    cands = seg.segment(img, ["tree canopy", "concrete wall"])
    assert 1 <= len(cands) <= 10  # at most 5 boxes per keyword call
    assert {c.keyword for c in cands} <= {"tree canopy", "concrete wall"}
    h, w = img.shape[:2]
    for c in cands:
        assert c.mask.shape == (h, w) and c.mask.dtype == np.bool_
        assert 0.0 <= c.score <= 1.0
        x0, y0, x1, y1 = c.box_xyxy_px
        assert 0 <= x0 <= x1 <= w and 0 <= y0 <= y1 <= h
    assert seg.segment(img, []) == []
    strict = GroundedSam2Segmenter(tiny_weights, device="cpu", box_threshold=1.0)
    assert strict.segment(img, ["tree canopy"]) == []  # nothing clears a score of 1


def test_each_token_is_owned_by_its_keyword(tiny_weights) -> None:
    from coglance.perception.teacher.grounded_sam2 import GroundedSam2Segmenter

    seg = GroundedSam2Segmenter(tiny_weights, device="cpu")
    owner = seg._token_keywords(
        "tree canopy . concrete wall .", ["tree canopy", "concrete wall"], 8
    )
    # [CLS] tree canopy . concrete wall . [SEP]
    assert owner.tolist() == [-1, 0, 0, -1, 1, 1, -1, -1]


def test_a_broken_checkpoint_is_unavailable_not_a_crash(tmp_path) -> None:
    pytest.importorskip("transformers")
    from coglance.perception.teacher.grounded_sam2 import GroundedSam2Segmenter

    fake_checkpoint(tmp_path / "gd", "grounding-dino")
    fake_checkpoint(tmp_path / "sam", "sam2")
    with pytest.raises(SegmenterUnavailable, match="cannot load"):
        GroundedSam2Segmenter(tmp_path, device="cpu")
