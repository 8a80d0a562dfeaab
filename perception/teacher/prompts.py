"""The teacher's prompts: versioned text files, filled with the platform context.

The files live in ``perception/teacher/prompts/`` (package data) and are named
``<name>.<version>.txt``. They follow the structure of the paper's appendix (single-pass
baseline, initial keyword prompt, self-review prompt with its output contract) in our
own words; :mod:`perception.teacher.contract` parses the answers they ask for.

Templates use ``string.Template`` placeholders (``${drone_alt_m}``), so the braces
and brackets of the output format need no escaping; a missing or unknown placeholder
is an error, never an empty hole in a prompt. :attr:`PromptSet.fingerprint` (SHA-256
of every template) goes into each frame's provenance, so a label can be traced to the
exact wording that produced it.
"""

from __future__ import annotations

import hashlib
import string
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from coglance.perception.teacher.contract import mask_letters
from coglance.perception.teacher.errors import TeacherError

__all__ = [
    "DEFAULT_PROMPT_VERSION",
    "PROMPT_NAMES",
    "PlatformContext",
    "PromptSet",
]

DEFAULT_PROMPT_VERSION = "v1"
#: Every template a prompt set must have.
PROMPT_NAMES = (
    "platform_context",
    "single_pass",
    "initial",
    "review",
    "review_followup",
    "correction",
)


@dataclass(frozen=True, kw_only=True)
class PlatformContext:
    """What the VLM is told about the two robots (paper defaults: 10 m, 45°, 0.5 m).

    Parameters
    ----------
    drone_alt_m
        Drone altitude above the ground when the frames were taken, metres.
    camera_pitch_down_deg
        Camera tilt below the horizon, degrees in (0, 90] (a mission file's
        ``camera_pitch_deg = -45`` is 45 here).
    ground_camera_height_m
        Height of the ground robot's camera above the ground, metres.
    """

    drone_alt_m: float = 10.0
    camera_pitch_down_deg: float = 45.0
    ground_camera_height_m: float = 0.5

    def __post_init__(self) -> None:
        if not self.drone_alt_m > 0:
            raise ValueError(f"drone_alt_m must be > 0, got {self.drone_alt_m}")
        if not 0 < self.camera_pitch_down_deg <= 90:
            raise ValueError(
                f"camera_pitch_down_deg must be in (0, 90], got {self.camera_pitch_down_deg}"
            )
        if not self.ground_camera_height_m > 0:
            raise ValueError(
                f"ground_camera_height_m must be > 0, got {self.ground_camera_height_m}"
            )

    def as_dict(self) -> dict[str, float]:
        return {
            "drone_alt_m": self.drone_alt_m,
            "camera_pitch_down_deg": self.camera_pitch_down_deg,
            "ground_camera_height_m": self.ground_camera_height_m,
        }


def _num(x: float) -> str:
    """A number as a person writes it: 10, 0.45, 12.5 (two decimals at most)."""
    return f"{round(x, 2):g}"


@dataclass(frozen=True)
class PromptSet:
    """One version of every prompt template.

    Load with :meth:`load`; render with the ``*_prompt`` methods.
    """

    version: str
    templates: Mapping[str, str]
    source: str

    @classmethod
    def load(cls, directory: Path | None = None, version: str = DEFAULT_PROMPT_VERSION):
        """Read ``<name>.<version>.txt`` for every name in :data:`PROMPT_NAMES`.

        ``directory`` ``None`` reads the templates shipped with the package; a user's
        own directory (with the same file names) lets prompts be tried without editing
        the package.
        """
        templates: dict[str, str] = {}
        base = (
            resources.files("coglance.perception.teacher") / "prompts"
            if directory is None
            else None
        )
        for name in PROMPT_NAMES:
            fname = f"{name}.{version}.txt"
            try:
                if directory is None:
                    assert base is not None
                    text = (base / fname).read_text(encoding="utf-8")
                else:
                    text = (Path(directory) / fname).read_text(encoding="utf-8")
            except FileNotFoundError as exc:
                where = "the package's prompts" if directory is None else str(directory)
                raise TeacherError(
                    f"prompt template {fname!r} not found in {where}; a prompt set needs "
                    f"{', '.join(n + '.' + version + '.txt' for n in PROMPT_NAMES)}"
                ) from exc
            templates[name] = text.strip("\n")
        source = "package" if directory is None else str(Path(directory).resolve())
        return cls(version, templates, source)

    @property
    def fingerprint(self) -> dict[str, str]:
        """SHA-256 (hex, first 16 digits) of every template, for provenance."""
        return {
            n: hashlib.sha256(t.encode("utf-8")).hexdigest()[:16]
            for n, t in sorted(self.templates.items())
        }

    def _render(self, name: str, values: Mapping[str, object]) -> str:
        tpl = string.Template(self.templates[name])
        try:
            return tpl.substitute({k: str(v) for k, v in values.items()})
        except KeyError as exc:
            raise TeacherError(
                f"prompt template {name}.{self.version}.txt uses ${{{exc.args[0]}}}, which "
                f"is not provided; available: {', '.join(sorted(values))}"
            ) from exc
        except ValueError as exc:
            raise TeacherError(
                f"prompt template {name}.{self.version}.txt has a malformed placeholder "
                f"({exc}); write $$ for a literal dollar sign"
            ) from exc

    def _context(self, ctx: PlatformContext) -> dict[str, str]:
        """The platform values and the rendered context block, for any template."""
        values = {
            "drone_alt_m": _num(ctx.drone_alt_m),
            "camera_pitch_down_deg": _num(ctx.camera_pitch_down_deg),
            "ground_camera_height_m": _num(ctx.ground_camera_height_m),
        }
        return {**values, "platform_context": self._render("platform_context", values)}

    def single_pass_prompt(self, ctx: PlatformContext) -> str:
        """The no-review baseline: keywords and platform labels in one answer."""
        return self._render("single_pass", self._context(ctx))

    def initial_prompt(self, ctx: PlatformContext) -> str:
        """The first turn of the self-review conversation: keywords only."""
        return self._render("initial", self._context(ctx))

    def review_prompt(self, ctx: PlatformContext, *, n_masks: int, keywords: Sequence[str]) -> str:
        """The first review turn over ``n_masks`` lettered masks."""
        return self._render(
            "review",
            {**self._context(ctx), **_mask_values(n_masks, keywords)},
        )

    def review_followup_prompt(self, *, n_masks: int, keywords: Sequence[str]) -> str:
        """A later review turn, over the masks of the corrected and new keywords."""
        return self._render("review_followup", _mask_values(n_masks, keywords))

    def correction_prompt(self, *, error: str, variables: Sequence[str]) -> str:
        """The one corrective re-ask after a malformed answer."""
        return self._render("correction", {"error": error, "variables": ", ".join(variables)})


def _mask_values(n_masks: int, keywords: Sequence[str]) -> dict[str, object]:
    letters = mask_letters(n_masks)
    quoted = ", ".join(f'"{k}"' for k in keywords) or "none"
    if n_masks == 0:
        sentence = (
            f"The detector found no mask for the keywords {quoted}, so the image has no "
            "overlay; REVIEW, KEEP, REQUIRED_PLATFORM and UPDATED_KEYWORDS are then empty, and "
            "NEW_KEYWORDS may name occluders with better keywords."
        )
    elif n_masks == 1:
        sentence = f"There is 1 lettered mask (a), from the keywords {quoted}."
    else:
        sentence = (
            f"There are {n_masks} lettered masks ({letters[0]} to {letters[-1]}), from the "
            f"keywords {quoted}."
        )
    return {
        "n_masks": n_masks,
        "mask_letters": ", ".join(letters) or "none",
        "mask_sentence": sentence,
        "keywords": quoted,
    }
