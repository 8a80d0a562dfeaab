"""The teacher: pseudo-labels from a vision-language model with contextual self-review.

Pipeline (paper §Perceptual Uncertainty Detection): the VLM names occluders as short
detector keywords; an open-vocabulary detector + segmenter turns keywords into
candidate masks; in a multi-turn self-review the VLM sees its candidates as lettered
overlays and keeps, drops or re-keywords each one and assigns platform labels. The
accepted masks are written as a YOLO-seg + COCO dataset with per-frame provenance.

Modules, one concept each:

* :mod:`~perception.teacher.vlm` — OpenAI-compatible chat-completions client
* :mod:`~perception.teacher.prompts` — versioned prompt files + platform context
* :mod:`~perception.teacher.contract` — strict parser/formatter of the answers
* :mod:`~perception.teacher.segmenter` — the open-vocabulary segmentation interface
* :mod:`~perception.teacher.grounded_sam2` — Grounding DINO + SAM 2 adapter (optional)
* :mod:`~perception.teacher.overlay` — lettered mask overlays
* :mod:`~perception.teacher.loop` — one frame: single pass or self-review
* :mod:`~perception.teacher.dataset` — YOLO-seg / COCO writers
* :mod:`~perception.teacher.run` — a directory of frames → dataset + provenance

Where no VLM is reachable, the distillation claim is tested with a simulated teacher:

* :mod:`~perception.teacher.simulated` — the seeded noise model (truth → pseudo-labels)
* :mod:`~perception.teacher.truth_objects` — its input: object masks and identities
* :mod:`~perception.teacher.simulated_run` — pseudo-label datasets in the ``teach`` layout
* :mod:`~perception.teacher.quality` — teacher quality with the evaluation code
* :mod:`~perception.teacher.noise_fit`, :mod:`~perception.teacher.presets` — fitted settings
* :mod:`~perception.teacher.intervals` — scene-bootstrap intervals
* :mod:`~perception.teacher.distill`, :mod:`~perception.teacher.distill_markdown` — the
  experiment behind ``coglance distill-report`` and its report
"""

from __future__ import annotations

from coglance.perception.teacher.errors import (
    AnswerFormatError,
    AnswerProblem,
    SegmenterUnavailable,
    TeacherError,
    VlmRejected,
    VlmRequestError,
    VlmTimeout,
)
from coglance.perception.teacher.loop import FrameLabelError, FrameTrace, LoopSettings, label_frame
from coglance.perception.teacher.presets import NO_REVIEW, PRESETS, SELF_REVIEW
from coglance.perception.teacher.prompts import PlatformContext, PromptSet
from coglance.perception.teacher.quality import QualityMeter, QualityTargets, score_dataset
from coglance.perception.teacher.run import FrameSource, TeachReport, discover_frames, teach
from coglance.perception.teacher.segmenter import Candidate, OpenVocabSegmenter
from coglance.perception.teacher.simulated import (
    NoiseSettings,
    PseudoLabel,
    TruthFrame,
    TruthObject,
    simulate_frame,
)
from coglance.perception.teacher.simulated_run import SimulatedFrame, simulate_teach
from coglance.perception.teacher.vlm import ChatClient, ChatReply, VlmConfig

__all__ = [
    "NO_REVIEW",
    "PRESETS",
    "SELF_REVIEW",
    "AnswerFormatError",
    "AnswerProblem",
    "Candidate",
    "ChatClient",
    "ChatReply",
    "FrameLabelError",
    "FrameSource",
    "FrameTrace",
    "LoopSettings",
    "NoiseSettings",
    "OpenVocabSegmenter",
    "PlatformContext",
    "PromptSet",
    "PseudoLabel",
    "QualityMeter",
    "QualityTargets",
    "SegmenterUnavailable",
    "SimulatedFrame",
    "TeachReport",
    "TeacherError",
    "TruthFrame",
    "TruthObject",
    "VlmConfig",
    "VlmRejected",
    "VlmRequestError",
    "VlmTimeout",
    "discover_frames",
    "label_frame",
    "score_dataset",
    "simulate_frame",
    "simulate_teach",
    "teach",
]
