"""The shared vocabulary of the method: platform-allocation labels.

Perception predicts them, UQ certifies them, planning routes by them; living here
(beside the error tree) lets every package use one enum without importing another
package's internals.
"""

from __future__ import annotations

import enum

__all__ = ["PLATFORM_LABELS", "PlatformLabel"]


class PlatformLabel(enum.Enum):
    """Which platform is *necessary* to resolve an occlusion (paper §Methodology).

    ``GROUND``: only the ground robot can see into it (e.g. under a canopy with
    clearance). ``EITHER``: either robot alone resolves it (a simple wall, vehicle or
    container). ``BOTH``: both are needed (compound or dense occlusions).
    """

    GROUND = "ground"
    EITHER = "either"
    BOTH = "both"


#: Class order used by models, datasets and calibration artifacts (index = class id).
PLATFORM_LABELS: tuple[PlatformLabel, ...] = (
    PlatformLabel.GROUND,
    PlatformLabel.EITHER,
    PlatformLabel.BOTH,
)
