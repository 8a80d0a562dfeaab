"""Ground-truth rules: is an object an occlusion, and which platform does it need?

The paper (§Methodology and its labelling prompts) defines an *occluded area* as space
hidden from the viewpoint by an object, large enough to conceal a person in a standing
or crouching posture, and the *platform label* as the platform that is *necessary* to
look into it: ``ground`` (hidden from above but inspectable at ground level, e.g. under
a canopy), ``either`` (a wall, vehicle or container the drone can overfly and the
ground robot can walk around), ``both`` (compound or dense occlusions neither platform
resolves alone: foliage plus a wall, a thicket hiding its interior).

These rules turn that into geometry, read off an object's parts (:mod:`sim.parts`).
The smallest person the world hides is crouching: :data:`CROUCH_HEIGHT_M` tall and
:data:`PERSON_WIDTH_M` across.

Hiding features of a part:

* **cover** — a ``CANOPY`` part whose clearance (bottom height) is at least
  :data:`CROUCH_HEIGHT_M` and whose footprint is at least :data:`COVER_MIN_M` across
  its narrow side: a crouching person fits beneath and is hidden from above. A canopy
  lower than that is treated as a dense mass reaching the ground.
* **interior** — a ``DENSE`` part reaching at least :data:`CROUCH_HEIGHT_M` up and at least
  :data:`INTERIOR_MIN_M` across its narrow side: a person fits inside it.
* **screen** — a ``SOLID`` or ``DENSE`` part whose top is at least
  :data:`CROUCH_HEIGHT_M` up and whose long side is at least :data:`SCREEN_MIN_M`:
  a crouching person fits in the space behind it.

``THIN`` and ``FLAT`` parts (trunks, poles, posts, markings, low plants) never hide
anything. An object is an occlusion when any part has a hiding feature, and then:

1. an **interior** makes it ``both`` (hidden from above and from the side);
2. a **cover** above a **screen** of the same object (their footprints overlap) makes
   it ``both`` (the canopy blinds the drone, the wall blinds the ground robot);
3. a **cover** alone makes it ``ground``;
4. a **screen** alone makes it ``either``.

The world generator keeps separate objects apart (a free-standing tree's crown never
overhangs another object's screen), so these per-object rules are the whole story.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from coglance.labels import PlatformLabel
from coglance.sim.parts import Part, Role

__all__ = [
    "COVER_MIN_M",
    "CROUCH_HEIGHT_M",
    "INTERIOR_MIN_M",
    "PERSON_WIDTH_M",
    "SCREEN_MIN_M",
    "Rule",
    "Verdict",
    "classify",
]

#: Height of a crouching person, the smallest posture the world hides (m).
CROUCH_HEIGHT_M = 1.0
#: Shoulder width of a person (m).
PERSON_WIDTH_M = 0.6
#: A cover must be this wide on its narrow side to hide a person from above (m).
COVER_MIN_M = 1.5
#: A dense mass must be this wide on its narrow side to hold a person inside (m).
INTERIOR_MIN_M = 1.5
#: A screen must be this long to hide a crouching person behind it (m).
SCREEN_MIN_M = 1.0


class Rule:
    """Names of the rules, as written in docs/world.md (stable strings for metadata)."""

    INTERIOR = "interior"  # rule 1
    COVER_OVER_SCREEN = "cover+screen"  # rule 2
    COVER = "cover"  # rule 3
    SCREEN = "screen"  # rule 4
    NONE = "hides-nothing"


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """The ground truth for one object."""

    is_occlusion: bool
    label: PlatformLabel | None
    rule: str


def _is_cover(p: Part) -> bool:
    return (
        p.role is Role.CANOPY and p.base_up_m >= CROUCH_HEIGHT_M and p.extents_m()[0] >= COVER_MIN_M
    )


def _is_dense(p: Part) -> bool:
    # a canopy too low to crouch under behaves like foliage reaching the ground
    return p.role is Role.DENSE or (p.role is Role.CANOPY and p.base_up_m < CROUCH_HEIGHT_M)


def _is_interior(p: Part) -> bool:
    return _is_dense(p) and p.top_up_m >= CROUCH_HEIGHT_M and p.extents_m()[0] >= INTERIOR_MIN_M


def _is_screen(p: Part) -> bool:
    return (
        (p.role is Role.SOLID or _is_dense(p))
        and p.top_up_m >= CROUCH_HEIGHT_M
        and p.base_up_m < CROUCH_HEIGHT_M
        and p.extents_m()[1] >= SCREEN_MIN_M
    )


def classify(parts: Sequence[Part]) -> Verdict:
    """Apply the rules (module docstring) to one object's parts."""
    covers = [p for p in parts if _is_cover(p)]
    screens = [p for p in parts if _is_screen(p)]
    if any(_is_interior(p) for p in parts):
        return Verdict(is_occlusion=True, label=PlatformLabel.BOTH, rule=Rule.INTERIOR)
    if covers and screens:
        for c in covers:
            for s in screens:
                if c.footprint.intersection(s.footprint).area > 1e-6:
                    return Verdict(
                        is_occlusion=True, label=PlatformLabel.BOTH, rule=Rule.COVER_OVER_SCREEN
                    )
    if covers:
        return Verdict(is_occlusion=True, label=PlatformLabel.GROUND, rule=Rule.COVER)
    if screens:
        return Verdict(is_occlusion=True, label=PlatformLabel.EITHER, rule=Rule.SCREEN)
    return Verdict(is_occlusion=False, label=None, rule=Rule.NONE)
