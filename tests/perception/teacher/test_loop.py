"""One frame through the self-review loop and the single-pass baseline."""

from __future__ import annotations

import copy
import logging
from collections.abc import Sequence
from typing import Any

import pytest

from coglance.labels import PlatformLabel
from coglance.perception.teacher.errors import VlmTimeout
from coglance.perception.teacher.loop import FrameLabelError, LoopSettings, Stage, label_frame
from coglance.perception.teacher.prompts import PlatformContext, PromptSet
from coglance.perception.teacher.segmenter import mask_iou
from coglance.perception.teacher.vlm import ChatReply
from tests.perception.teacher.scripted import (
    DEFAULT_TABLE,
    ScriptedSegmenter,
    initial,
    review,
    scene_image,
    scene_masks,
    single,
)

PROMPTS = PromptSet.load()
CTX = PlatformContext(drone_alt_m=12.0, camera_pitch_down_deg=40.0, ground_camera_height_m=0.6)


class FakeVlm:
    """In-process ChatCompleter: scripted answers, a copy of every request."""

    def __init__(self, answers: Sequence[str | Exception]) -> None:
        self.answers = list(answers)
        self.requests: list[list[dict[str, Any]]] = []

    def complete(self, messages):
        self.requests.append(copy.deepcopy(list(messages)))
        a = self.answers.pop(0)
        if isinstance(a, Exception):
            raise a
        return ChatReply(
            text=a,
            prompt_tokens=1000,
            completion_tokens=50,
            total_tokens=1050,
            latency_s=0.5,
            attempts=1,
            finish_reason="stop",
            model="fake",
        )


def run(answers, *, table=None, **settings):
    vlm = FakeVlm(answers)
    seg = ScriptedSegmenter(dict(table or DEFAULT_TABLE))
    trace = label_frame(
        scene_image(),
        client=vlm,
        segmenter=seg,
        prompts=PROMPTS,
        context=CTX,
        settings=LoopSettings(**settings),
    )
    return trace, vlm, seg


def labels_by_object(trace) -> dict[str, PlatformLabel]:
    truth = scene_masks()
    out = {}
    for lab in trace.labels:
        best = max(truth, key=lambda k: mask_iou(truth[k], lab.mask))
        assert mask_iou(truth[best], lab.mask) == 1.0
        out[best] = lab.label
    return out


def test_self_review_keeps_drops_rekeywords_and_finds_missed_occluders() -> None:
    answers = [
        initial("tree canopy", "concrete wall", "dark patch"),
        # masks by score: a canopy (0.9), b misaligned wall (0.6), c shadow (0.5)
        review(["keep", "remove bad", "remove wrong"], ["ground"], ["brick wall"], ["tall grass"]),
        # new masks, best score first: a brick wall (0.8), b tall grass (0.7)
        review(["keep", "keep"], ["either", "both"]),
    ]
    trace, _, seg = run(answers)
    assert labels_by_object(trace) == {
        "canopy": PlatformLabel.GROUND,
        "wall": PlatformLabel.EITHER,
        "grass": PlatformLabel.BOTH,
    }
    assert seg.calls == [
        ("tree canopy", "concrete wall", "dark patch"),
        ("brick wall", "tall grass"),
    ]
    assert trace.review_turns == 2 and trace.unreviewed_keywords == ()
    assert [lab.turn for lab in trace.labels] == [1, 2, 2]
    assert [c.stage for c in trace.vlm_calls] == [Stage.INITIAL, Stage.REVIEW, Stage.REVIEW]


def test_the_conversation_keeps_its_context_across_turns() -> None:
    answers = [
        initial("tree canopy", "concrete wall"),
        review(["keep", "remove bad"], ["ground"], ["brick wall"]),
        review(["keep"], ["either"]),
    ]
    _, vlm, _ = run(answers)
    sizes = [len(r) for r in vlm.requests]
    assert sizes == [1, 3, 5]  # user, +assistant+user, +assistant+user
    last = vlm.requests[-1]
    assert [m["role"] for m in last] == ["user", "assistant", "user", "assistant", "user"]
    assert last[1]["content"] == answers[0] and last[3]["content"] == answers[1]
    # every user turn carries its image: the frame, then a lettered overlay each turn
    images = [m["content"][1]["image_url"]["url"] for m in last if m["role"] == "user"]
    assert len(images) == 3 and len(set(images)) == 3
    first_text = last[0]["content"][0]["text"]
    assert "12 m" in first_text and "40 degrees" in first_text and "0.6 m" in first_text
    assert "There are 2 lettered masks (a to b)" in last[2]["content"][0]["text"]
    assert '"brick wall"' in last[4]["content"][0]["text"]


def test_review_turns_are_bounded() -> None:
    answers = [
        initial("concrete wall"),
        review(["remove bad"], [], ["brick wall"]),
        review(["remove bad"], [], ["concrete wall"]),  # would go round for ever
    ]
    table = {
        **DEFAULT_TABLE,
        "concrete wall": [("wall_misaligned", 0.6)],
        "brick wall": [("grass", 0.4)],
    }
    trace, vlm, _ = run(answers, table=table, max_review_turns=2)
    assert trace.review_turns == 2 and trace.labels == []
    assert trace.unreviewed_keywords == ("concrete wall",)
    assert len(vlm.requests) == 3


def test_a_mask_already_shown_is_not_shown_again() -> None:
    answers = [
        initial("tree canopy"),
        review(["remove bad"], [], ["tree canopy"]),  # same keyword → same mask → nothing new
    ]
    trace, vlm, seg = run(answers)
    assert len(seg.calls) == 2 and len(vlm.requests) == 2
    assert trace.review_turns == 1 and trace.labels == []
    assert trace.segmenter_calls[1].n_candidates == 1 and trace.segmenter_calls[1].n_shown == 0


def test_no_occlusion_answer_ends_the_frame_with_no_labels() -> None:
    trace, vlm, seg = run([initial()])
    assert trace.labels == [] and seg.calls == [] and len(vlm.requests) == 1


def test_keywords_without_masks_get_one_review_turn_to_rekeyword() -> None:
    answers = [
        initial("stone fence"),  # the segmenter knows nothing by that name
        "REVIEW = np.array([])\nKEEP = np.array([])\nREQUIRED_PLATFORM = np.array([])\n"
        'UPDATED_KEYWORDS = np.array([])\nNEW_KEYWORDS = np.array(["brick wall"])',
        review(["keep"], ["either"]),
    ]
    trace, vlm, _ = run(answers)
    assert labels_by_object(trace) == {"wall": PlatformLabel.EITHER}
    assert "found no mask" in vlm.requests[1][-1]["content"][0]["text"]


def test_a_malformed_answer_gets_one_corrective_reask(caplog) -> None:
    bad = review(["keep", "remove wrong"], ["ground"]).replace('["ground"]', '["air"]')
    answers = [
        initial("tree canopy", "dark patch"),
        bad,
        review(["keep", "remove wrong"], ["ground"]),
    ]
    with caplog.at_level(logging.WARNING, logger="coglance.teacher"):
        trace, vlm, _ = run(answers)
    assert labels_by_object(trace) == {"canopy": PlatformLabel.GROUND}
    assert "unknown label" in caplog.text and "'air'" in caplog.text
    correction = vlm.requests[2][-1]
    assert correction["role"] == "user" and len(correction["content"]) == 1  # text only
    assert "'air'" in correction["content"][0]["text"]
    assert "REVIEW, KEEP, REQUIRED_PLATFORM" in correction["content"][0]["text"]
    calls = trace.vlm_calls
    assert [c.corrective for c in calls] == [False, False, True]
    assert calls[1].problem == "unknown label" and calls[2].problem is None
    assert trace.corrective_asks == 1
    assert trace.tokens() == {"prompt_tokens": 3000, "completion_tokens": 150, "total_tokens": 3150}


def test_malformed_twice_fails_the_frame_without_labels() -> None:
    answers = [
        initial("tree canopy"),
        "KEEP = a",
        "I'm sorry, I can only describe the image.",
    ]
    with pytest.raises(FrameLabelError) as info:
        run(answers)
    trace = info.value.trace
    assert trace.labels == []
    assert [c.problem for c in trace.vlm_calls] == [None, "bad quoting", "stray text"]
    assert "malformed twice" in str(info.value)


def test_a_vlm_failure_fails_the_frame_and_keeps_the_spent_calls() -> None:
    answers = [initial("tree canopy"), VlmTimeout("no answer", attempts=4)]
    with pytest.raises(FrameLabelError) as info:
        run(answers)
    assert isinstance(info.value.__cause__, VlmTimeout)
    calls = info.value.trace.vlm_calls
    assert len(calls) == 2 and calls[1].attempts == 4 and calls[1].problem == "request failed"


def test_single_pass_labels_every_mask_by_its_keyword() -> None:
    answers = [single(("tree canopy", "ground"), ("concrete wall", "either"))]
    trace, vlm, _ = run(answers, review=False)
    assert labels_by_object(trace) == {
        "canopy": PlatformLabel.GROUND,
        "wall_misaligned": PlatformLabel.EITHER,  # no review: the bad mask stays
    }
    assert len(vlm.requests) == 1 and trace.review_turns == 0 and trace.mode == "single_pass"
    assert "REQUIRED_PLATFORM" in vlm.requests[0][0]["content"][0]["text"]


def test_tiny_masks_are_never_shown() -> None:
    table = {"tree canopy": [("canopy", 0.9)]}
    trace, _, _ = run([initial("tree canopy"), review(["keep"], ["ground"])], table=table)
    assert len(trace.labels) == 1
    # 0.5 of the frame minimum: the 50×40 canopy (≈10 %) is dropped before review
    trace2, vlm2, _ = run(
        [initial("tree canopy"), review([], [])], table=table, min_mask_area_frac=0.5
    )
    assert trace2.labels == [] and "found no mask" in vlm2.requests[1][-1]["content"][0]["text"]


def test_segmenter_contract_violation_is_an_error() -> None:
    class Liar(ScriptedSegmenter):
        def segment(self, image_bgr, keywords):
            out = super().segment(image_bgr, keywords)
            return [type(c)(mask=c.mask, score=c.score, keyword="something else") for c in out]

    from coglance.perception.teacher.errors import TeacherError

    with pytest.raises(TeacherError, match="something else"):
        label_frame(
            scene_image(),
            client=FakeVlm([initial("tree canopy")]),
            segmenter=Liar(dict(DEFAULT_TABLE)),
            prompts=PROMPTS,
            context=CTX,
        )


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError):
        LoopSettings(max_review_turns=0)
    with pytest.raises(ValueError):
        LoopSettings(max_masks_per_turn=27)
    with pytest.raises(ValueError):
        LoopSettings(image_detail="medium")
