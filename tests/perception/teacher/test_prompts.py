"""Prompt files: versioned, filled from the platform context, nothing left unfilled."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from coglance.perception.teacher.errors import TeacherError
from coglance.perception.teacher.prompts import PROMPT_NAMES, PlatformContext, PromptSet

PLACEHOLDER = re.compile(r"\$\{?[A-Za-z_]")


def all_prompts(p: PromptSet, ctx: PlatformContext) -> list[str]:
    return [
        p.single_pass_prompt(ctx),
        p.initial_prompt(ctx),
        p.review_prompt(ctx, n_masks=3, keywords=["tree canopy", "concrete wall"]),
        p.review_followup_prompt(n_masks=1, keywords=["brick wall"]),
        p.correction_prompt(error="bad quoting: x", variables=["KEEP", "REVIEW"]),
    ]


def test_shipped_prompts_fill_every_placeholder() -> None:
    p = PromptSet.load()
    ctx = PlatformContext(drone_alt_m=15.0, camera_pitch_down_deg=60.0, ground_camera_height_m=0.45)
    for text in all_prompts(p, ctx):
        assert not PLACEHOLDER.search(text), text
    single, init, rev, follow, corr = all_prompts(p, ctx)
    for t in (single, init, rev):
        assert "15 m" in t and "60 degrees" in t and "0.45 m" in t
    assert "REQUIRED_PLATFORM" in single and "REQUIRED_PLATFORM" not in init
    assert "exactly 3 double-quoted entries" in rev and "(a, b, c)" in rev
    assert '"tree canopy", "concrete wall"' in rev
    assert "There is 1 lettered mask (a)" in follow and '"brick wall"' in follow
    assert "bad quoting: x" in corr and "KEEP, REVIEW" in corr
    assert p.version == "v1" and set(p.fingerprint) == set(PROMPT_NAMES)


def test_zero_masks_are_explained() -> None:
    text = PromptSet.load().review_prompt(PlatformContext(), n_masks=0, keywords=["stone fence"])
    assert "found no mask" in text and '"stone fence"' in text


def test_a_users_prompt_directory_and_its_errors(tmp_path: Path) -> None:
    pkg = Path(__file__).resolve().parents[3] / "perception/teacher/prompts"
    d = tmp_path / "prompts"
    shutil.copytree(pkg, d)
    for f in d.glob("*.v1.txt"):
        f.rename(d / f.name.replace(".v1.", ".v2."))
    (d / "initial.v2.txt").write_text("Look from ${drone_alt_m} m.\n${platform_context}")
    p = PromptSet.load(d, "v2")
    assert p.initial_prompt(PlatformContext()).startswith("Look from 10 m.")
    assert p.fingerprint["initial"] != PromptSet.load().fingerprint["initial"]
    broken = PromptSet(p.version, {**p.templates, "correction": "${drone_alt_m}"}, "x")
    with pytest.raises(TeacherError, match="drone_alt_m"):
        broken.correction_prompt(error="e", variables=[])
    (d / "review.v2.txt").unlink()
    with pytest.raises(TeacherError, match=r"review\.v2\.txt"):
        PromptSet.load(d, "v2")
    with pytest.raises(TeacherError, match="not found"):
        PromptSet.load(None, "v9")


def test_context_is_validated() -> None:
    for bad in ({"drone_alt_m": 0}, {"camera_pitch_down_deg": 0}, {"ground_camera_height_m": -1}):
        with pytest.raises(ValueError):
            PlatformContext(**bad)
