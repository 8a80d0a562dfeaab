"""The simulated teacher's two settings, fitted to the paper's VLM teacher quality.

``NO_REVIEW`` stands for the paper's single-pass VLM baseline, ``SELF_REVIEW`` for the
VLM with contextual self-review. Their *assumed* fields — misalignment and merge rates
(self-review drops and re-keywords bad masks, so it has fewer), persistence 0.5,
boundary jitter 1 px — were set by hand; the *fitted* fields (per-class miss rates,
confusion diagonal, spurious rates and labels) were fitted with
:func:`perception.teacher.noise_fit.fit_noise` on 600 training frames of the
simulated world, by::

    coglance distill-report --data DIR --out REPORT_DIR --fit-only --fit-frames 600 \\
        --fit-rounds 16 --seed 0

with ``DIR`` = ``coglance sim dataset --frames 1600 --scenario mixed --seed 10
--split 0.75,0.1,0.15`` (it writes ``REPORT_DIR/fitted_teachers.json``; the values
below are those, rounded to three places). The figures they reach, on the training
frames and on held-out scenes, are in docs/teacher.md.
"""

from __future__ import annotations

from coglance.perception.teacher.quality import PAPER_NO_REVIEW, PAPER_SELF_REVIEW, QualityTargets
from coglance.perception.teacher.simulated import NoiseSettings, confusion_from_diagonal

__all__ = ["NO_REVIEW", "PRESETS", "SELF_REVIEW", "TARGETS"]

NO_REVIEW = NoiseSettings(
    name="no-review",
    miss_prob=(0.094, 0.262, 0.447),
    misalign_prob=0.30,
    merge_prob=0.30,
    confusion=confusion_from_diagonal((0.348, 0.943, 0.668)),
    negative_prob=0.738,
    background_rate=1.223,
    spurious_labels=(0.068, 0.872, 0.060),
)

SELF_REVIEW = NoiseSettings(
    name="self-review",
    miss_prob=(0.151, 0.182, 0.233),
    misalign_prob=0.15,
    merge_prob=0.15,
    confusion=confusion_from_diagonal((0.873, 0.900, 0.560)),
    negative_prob=0.889,
    background_rate=1.472,
    spurious_labels=(0.100, 0.772, 0.128),
)

#: The shipped settings by name.
PRESETS: dict[str, NoiseSettings] = {s.name: s for s in (NO_REVIEW, SELF_REVIEW)}
#: What each preset was fitted to.
TARGETS: dict[str, QualityTargets] = {
    "no-review": PAPER_NO_REVIEW,
    "self-review": PAPER_SELF_REVIEW,
}
