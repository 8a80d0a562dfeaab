"""A simulated VLM teacher: pseudo-labels made from ground truth by a seeded noise model.

Where no vision-language model is reachable (this machine, CI), the distillation claim
of the paper can still be tested if the teacher's *errors* are modelled: the student
is trained on noisy pseudo-labels, never on the truth, and both are scored against the
truth. This module is that teacher. It sees one frame's true occlusion masks with
their platform labels and the masks of the visible *negatives* (objects that hide no
person-sized space: small bushes, poles, rocks, markings …) and returns the masks and
labels a VLM + open-vocabulary segmenter pipeline would plausibly have produced.

Noise model, applied in this order to one frame (every probability is a field of
:class:`NoiseSettings`):

1. **Merge** — every pair of true occlusion masks that touch or lie within
   ``merge_gap_px`` of each other is merged with probability ``merge_prob`` (one
   keyword such as "shipping containers" grounded as one mask over a row). Merged
   pairs chain (union-find); the merged mask is the union, closed over the gap, and
   takes the label of its largest member.
2. **Miss** — each (possibly merged) occlusion is dropped with probability
   ``miss_prob[c]`` of its true class ``c``.
3. **Misalign** — a kept mask is distorted with probability ``misalign_prob`` by one
   of four mechanisms chosen uniformly, with severity ``s ~ U(0.15, 0.85)`` and
   ``D = sqrt(mask area)``: *shift* by ``s·D`` pixels in a random direction; *dilate*
   by a radius of ``s·D/2`` (the segment bleeds into its surroundings); *erode* by
   ``s·D/4``; *crop* to the part on one side of a random line keeping ``1 − s`` of
   the mask (only a sub-part was segmented). Whether the result still matches the
   truth at IoU 0.5 is not decided here — it is measured.
4. **Label** — the pseudo-label of a kept mask is drawn from row ``c`` of the
   ``confusion`` matrix (rows: true class, columns: pseudo-label, in
   :data:`coglance.labels.PLATFORM_LABELS` order).
5. **Spurious masks** — each visible negative (at least ``min_mask_frac`` of the
   frame) is labelled as an occlusion with probability ``negative_prob``, with its own
   rendered mask; and ``Poisson(background_rate)`` *background* blobs per frame
   (shadows, ground patches, texture the detector grounded) are added: ellipses of
   0.2–4 % of the frame with aspect ratio 1–3 at a random place, minus every object's
   pixels. Both get a label drawn from ``spurious_labels``.
6. **Boundary jitter** — every output mask is shifted by a rounded
   ``N(0, jitter_px)`` pixel offset per axis (segment boundaries are never exact).

Outputs smaller than ``min_mask_frac`` of the frame are dropped (a distortion can
erase a mask: that occlusion is then *lost*, which the events record).

**Persistence.** A VLM tends to make the same mistake on the same object from one
frame to the next. Each random decision about an object (merge a pair, miss, misalign
and how, which label, flag a negative) is, with probability ``persistence``, taken
from a uniform number fixed for that object (a hash of the seed, the object's key
and the decision), and otherwise from the frame's own stream. ``persistence = 0``
makes all errors independent between frames — the easiest case for a student to
average out —, ``1`` makes them fully systematic per object.

Determinism: the same frame (name and objects), settings and seed give the same
pseudo-labels, bit for bit, in any order of calls; the frame's stream is seeded from
a SHA-256 of its name.
"""

from __future__ import annotations

import enum
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.teacher.errors import TeacherError

__all__ = [
    "CONFUSION_SPLIT",
    "Distortion",
    "FrameLabels",
    "NoiseSettings",
    "Origin",
    "PseudoLabel",
    "TruthFrame",
    "TruthObject",
    "confusion_from_diagonal",
    "distort_mask",
    "simulate_frame",
]

_K = len(PLATFORM_LABELS)
_SEVERITY = (0.15, 0.85)
_BLOB_FRACTION = (0.002, 0.04)
_BLOB_ASPECT = (1.0, 3.0)

#: How a label error is split between the two wrong classes (rows: true class,
#: columns: pseudo-label; diagonal unused). From the paper's discussion: a canopy one
#: can walk under (``ground``) is mostly taken for a plain screen (``either``); a
#: thicket or compound (``both``) for either of its parts.
CONFUSION_SPLIT: tuple[tuple[float, ...], ...] = (
    (0.0, 0.8, 0.2),  # ground → mostly either
    (0.5, 0.0, 0.5),  # either → ground or both alike
    (0.4, 0.6, 0.0),  # both → either, then ground
)


class Origin(enum.Enum):
    """Where a pseudo-label came from."""

    TRUTH = "truth"  # one true occlusion (possibly distorted)
    MERGED = "merged"  # several adjacent true occlusions as one mask
    NEGATIVE = "negative"  # a visible non-occluder flagged as an occlusion
    BACKGROUND = "background"  # a blob of ground with no object


class Distortion(enum.Enum):
    """Misalignment mechanisms (step 3 of the noise model)."""

    SHIFT = "shift"
    DILATE = "dilate"
    ERODE = "erode"
    CROP = "crop"


def confusion_from_diagonal(
    diagonal: Sequence[float],
    split: Sequence[Sequence[float]] = CONFUSION_SPLIT,
) -> tuple[tuple[float, ...], ...]:
    """A row-stochastic confusion matrix with the given diagonal.

    The off-diagonal mass ``1 − d_c`` of row ``c`` is shared by ``split[c]``.
    """
    rows = []
    for c in range(_K):
        d = float(diagonal[c])
        w = np.array(split[c], np.float64)
        w[c] = 0.0
        w = w / w.sum()
        row = (1.0 - d) * w
        row[c] = d
        rows.append(tuple(float(v) for v in row))
    return tuple(rows)


def _check_prob(name: str, v: float) -> None:
    if not 0.0 <= v <= 1.0 or math.isnan(v):
        raise TeacherError(f"noise settings: {name} must be a probability in [0, 1], got {v}")


def _check_dist(name: str, row: Sequence[float]) -> None:
    if len(row) != _K or any(v < 0 for v in row) or not math.isclose(sum(row), 1.0, abs_tol=1e-6):
        raise TeacherError(
            f"noise settings: {name} must be {_K} probabilities (ground, either, both) summing "
            f"to 1, got {list(row)}"
        )


@dataclass(frozen=True, kw_only=True)
class NoiseSettings:
    """One teacher's noise model (see the module docstring for each step).

    Per-class tuples are in :data:`coglance.labels.PLATFORM_LABELS` order
    (ground, either, both).
    """

    name: str
    miss_prob: tuple[float, float, float]
    misalign_prob: float
    merge_prob: float
    confusion: tuple[tuple[float, ...], ...]
    negative_prob: float
    background_rate: float
    spurious_labels: tuple[float, float, float]
    merge_gap_px: int = 2
    persistence: float = 0.5
    jitter_px: float = 1.0
    min_mask_frac: float = 40 / (320 * 240)

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("-", "").replace("_", "").isalnum():
            raise TeacherError(
                f"noise settings: name must be letters, digits, '-' or '_', got {self.name!r}"
            )
        if len(self.miss_prob) != _K:
            raise TeacherError(f"noise settings: miss_prob needs {_K} values, got {self.miss_prob}")
        for c, v in zip(PLATFORM_LABELS, self.miss_prob, strict=True):
            _check_prob(f"miss_prob[{c.value}]", v)
        for k in ("misalign_prob", "merge_prob", "negative_prob", "persistence"):
            _check_prob(k, getattr(self, k))
        if len(self.confusion) != _K:
            raise TeacherError(f"noise settings: confusion needs {_K} rows")
        for c, row in zip(PLATFORM_LABELS, self.confusion, strict=True):
            _check_dist(f"confusion[{c.value}]", row)
        _check_dist("spurious_labels", self.spurious_labels)
        if not self.background_rate >= 0:
            raise TeacherError(
                f"noise settings: background_rate must be >= 0, got {self.background_rate}"
            )
        if self.merge_gap_px < 0 or not self.jitter_px >= 0:
            raise TeacherError("noise settings: merge_gap_px and jitter_px must be >= 0")
        if not 0.0 <= self.min_mask_frac < 0.5:
            raise TeacherError(
                f"noise settings: min_mask_frac must be in [0, 0.5), got {self.min_mask_frac}"
            )

    def with_(self, **changes: Any) -> NoiseSettings:
        """A copy with some fields changed (checked again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["confusion"] = [list(r) for r in self.confusion]
        for k in ("miss_prob", "spurious_labels"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> NoiseSettings:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming them."""
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(d) - known)
        if extra:
            raise TeacherError(f"noise settings: unknown keys {extra}; known: {sorted(known)}")
        f = dict(d)
        try:
            f["miss_prob"] = tuple(float(v) for v in f["miss_prob"])
            f["spurious_labels"] = tuple(float(v) for v in f["spurious_labels"])
            f["confusion"] = tuple(tuple(float(v) for v in r) for r in f["confusion"])
            return cls(**f)
        except (KeyError, TypeError, ValueError) as exc:
            raise TeacherError(f"noise settings: {exc}") from exc

    @classmethod
    def exact(cls, name: str = "exact") -> NoiseSettings:
        """A teacher that makes no mistakes (the truth itself, for reference runs)."""
        return cls(
            name=name,
            miss_prob=(0.0, 0.0, 0.0),
            misalign_prob=0.0,
            merge_prob=0.0,
            confusion=confusion_from_diagonal((1.0, 1.0, 1.0)),
            negative_prob=0.0,
            background_rate=0.0,
            spurious_labels=(1 / 3, 1 / 3, 1 / 3),
            persistence=0.0,
            jitter_px=0.0,
            min_mask_frac=0.0,
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class TruthObject:
    """One object of a frame's ground truth.

    Parameters
    ----------
    key
        Stable identity of the object across frames (e.g. ``"s00012/tree-05"``): the
        persistent decisions are keyed on it.
    mask
        ``(H, W)`` bool visible mask.
    label
        Platform label of an occlusion; ``None`` for a negative.
    kind
        Object kind, for the records (``"small-bush"``).
    """

    key: str
    mask: np.ndarray = field(repr=False)
    label: PlatformLabel | None
    kind: str = ""


@dataclass(frozen=True, kw_only=True, eq=False)
class TruthFrame:
    """A frame's ground truth: its true occlusions and its visible negatives."""

    name: str
    height_px: int
    width_px: int
    occlusions: tuple[TruthObject, ...]
    negatives: tuple[TruthObject, ...] = ()

    def __post_init__(self) -> None:
        for o in (*self.occlusions, *self.negatives):
            if o.mask.shape != (self.height_px, self.width_px) or o.mask.dtype != bool:
                raise TeacherError(
                    f"frame {self.name}: object {o.key!r} mask is {o.mask.dtype} "
                    f"{o.mask.shape}, expected bool ({self.height_px}, {self.width_px})"
                )
        for o in self.occlusions:
            if o.label is None:
                raise TeacherError(f"frame {self.name}: occlusion {o.key!r} has no label")
        for o in self.negatives:
            if o.label is not None:
                raise TeacherError(f"frame {self.name}: negative {o.key!r} has a label")


@dataclass(frozen=True, kw_only=True, eq=False)
class PseudoLabel:
    """One mask the simulated teacher labelled as an occlusion."""

    mask: np.ndarray = field(repr=False)
    label: PlatformLabel
    origin: Origin
    sources: tuple[str, ...]  # keys of the truth objects it came from (none: background)
    distortion: Distortion | None = None


@dataclass(frozen=True, kw_only=True, eq=False)
class FrameLabels:
    """The simulated teacher's answer for one frame, with what happened to each object."""

    name: str
    labels: tuple[PseudoLabel, ...]
    events: tuple[dict[str, Any], ...]


def _hash_u(*parts: object) -> float:
    h = hashlib.sha256("|".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(h[:8], "big") / 2**64


def _frame_seed(seed: int, name: str) -> list[int]:
    h = hashlib.sha256(f"frame|{name}".encode()).digest()
    return [int(seed) & 0xFFFFFFFF, int.from_bytes(h[:8], "big")]


class _Draws:
    """Uniform numbers for one frame: per-object persistent or per-frame."""

    def __init__(self, settings: NoiseSettings, seed: int, name: str) -> None:
        self.rng = np.random.default_rng(_frame_seed(seed, name))
        self.seed = seed
        self.persistence = settings.persistence

    def u(self, key: str, what: str) -> float:
        # Always draw both numbers so the stream does not depend on earlier branches.
        pick, fresh = self.rng.random(2)
        if pick < self.persistence:
            return _hash_u(self.seed, key, what)
        return float(fresh)


def _pick(dist: Sequence[float], u: float) -> int:
    cdf = np.cumsum(np.asarray(dist, np.float64))
    return int(min(np.searchsorted(cdf, u * cdf[-1], side="right"), len(cdf) - 1))


def _disk(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def _shift(mask: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """Translate a mask by whole pixels; what leaves the frame is lost."""
    h, w = mask.shape
    out = np.zeros_like(mask)
    if abs(dx) >= w or abs(dy) >= h:
        return out
    src = mask[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)]
    out[max(0, dy) : max(0, dy) + src.shape[0], max(0, dx) : max(0, dx) + src.shape[1]] = src
    return out


def distort_mask(
    mask: np.ndarray, kind: Distortion, severity: float, angle_rad: float
) -> np.ndarray:
    """One misalignment (step 3 of the module docstring) of a ``(H, W)`` bool mask.

    ``severity`` in ``(0, 1)``; ``angle_rad`` is the shift direction (image x right,
    y down) or the direction along which the crop cuts away the far part.
    """
    if not mask.any():
        return mask.copy()
    size = math.sqrt(float(mask.sum()))
    if kind is Distortion.SHIFT:
        d = severity * size
        return _shift(mask, round(d * math.cos(angle_rad)), round(d * math.sin(angle_rad)))
    if kind is Distortion.DILATE:
        r = max(1, round(severity * size / 2))
        return cv2.dilate(mask.astype(np.uint8), _disk(r)).astype(bool)
    if kind is Distortion.ERODE:
        r = max(1, round(severity * size / 4))
        return cv2.erode(mask.astype(np.uint8), _disk(r)).astype(bool)
    rows, cols = np.nonzero(mask)
    proj = cols * math.cos(angle_rad) + rows * math.sin(angle_rad)
    keep = proj <= np.quantile(proj, 1.0 - severity)
    out = np.zeros_like(mask)
    out[rows[keep], cols[keep]] = True
    return out


def _merge_groups(
    occ: Sequence[TruthObject], settings: NoiseSettings, draws: _Draws
) -> list[list[int]]:
    """Union-find over adjacent pairs chosen for merging; groups in first-member order."""
    n = len(occ)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if settings.merge_prob > 0 and n > 1:
        kernel = _disk(max(1, settings.merge_gap_px))
        grown = [cv2.dilate(o.mask.astype(np.uint8), kernel).astype(bool) for o in occ]
        for i in range(n):
            for j in range(i + 1, n):
                if not (grown[i] & occ[j].mask).any():
                    continue
                pair = "+".join(sorted((occ[i].key, occ[j].key)))
                if draws.u(pair, "merge") < settings.merge_prob:
                    parent[find(j)] = find(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


def _blob(rng: np.random.Generator, h: int, w: int, taken: np.ndarray) -> np.ndarray:
    area = math.exp(rng.uniform(*np.log(_BLOB_FRACTION))) * h * w
    aspect = float(rng.uniform(*_BLOB_ASPECT))
    ax = math.sqrt(area * aspect / math.pi)
    ay = math.sqrt(area / (aspect * math.pi))
    cx, cy = float(rng.uniform(0, w)), float(rng.uniform(0, h))
    angle = float(rng.uniform(0, 180))
    img = np.zeros((h, w), np.uint8)
    cv2.ellipse(img, ((cx, cy), (2 * ax, 2 * ay), angle), 1, -1)
    return img.astype(bool) & ~taken


def simulate_frame(frame: TruthFrame, settings: NoiseSettings, *, seed: int) -> FrameLabels:
    """The simulated teacher's pseudo-labels for one frame (see the module docstring).

    Parameters
    ----------
    frame
        The frame's truth.
    settings
        The noise model.
    seed
        Master seed; with the frame's name it seeds everything.

    Returns
    -------
    FrameLabels
        Labels in a shuffled order (a teacher has no preferred order) and one event per
        truth object and per spurious mask, for the provenance record.
    """
    h, w = frame.height_px, frame.width_px
    min_px = settings.min_mask_frac * h * w
    draws = _Draws(settings, seed, frame.name)
    rng = draws.rng
    occ = frame.occlusions
    out: list[PseudoLabel] = []
    events: list[dict[str, Any]] = []
    close_kernel = _disk(max(1, settings.merge_gap_px))
    for group in _merge_groups(occ, settings, draws):
        members = [occ[i] for i in group]
        if len(members) == 1:
            key, mask, origin = members[0].key, members[0].mask, Origin.TRUTH
        else:
            key = "+".join(sorted(m.key for m in members))
            union = np.logical_or.reduce([m.mask for m in members])
            closed = cv2.morphologyEx(union.astype(np.uint8), cv2.MORPH_CLOSE, close_kernel)
            mask, origin = closed.astype(bool), Origin.MERGED
        main = max(members, key=lambda m: int(m.mask.sum()))
        assert main.label is not None
        true_c = PLATFORM_LABELS.index(main.label)
        ev: dict[str, Any] = {
            "origin": origin.value,
            "objects": [m.key for m in members],
            "true_label": main.label.value,
        }
        events.append(ev)
        if draws.u(key, "miss") < settings.miss_prob[true_c]:
            ev["fate"] = "missed"
            continue
        distortion = None
        if draws.u(key, "misalign") < settings.misalign_prob:
            distortion = list(Distortion)[min(int(draws.u(key, "how") * 4), 3)]
            severity = float(rng.uniform(*_SEVERITY))
            angle = float(rng.uniform(0, 2 * math.pi))
            mask = distort_mask(mask, distortion, severity, angle)
            ev["distortion"] = {"kind": distortion.value, "severity": round(severity, 4)}
        label = PLATFORM_LABELS[_pick(settings.confusion[true_c], draws.u(key, "label"))]
        mask = _jitter(mask, rng, settings.jitter_px)
        if mask.sum() < max(min_px, 1):
            ev["fate"] = "lost"
            continue
        ev["fate"] = "kept"
        ev["pseudo_label"] = label.value
        sources = tuple(m.key for m in members)
        out.append(
            PseudoLabel(
                mask=mask, label=label, origin=origin, sources=sources, distortion=distortion
            )
        )
    for neg in frame.negatives:
        if neg.mask.sum() < max(min_px, 1):
            continue
        flagged = draws.u(neg.key, "flag") < settings.negative_prob
        u_label = draws.u(neg.key, "label")
        if not flagged:
            continue
        label = PLATFORM_LABELS[_pick(settings.spurious_labels, u_label)]
        mask = _jitter(neg.mask, rng, settings.jitter_px)
        if mask.sum() < max(min_px, 1):
            continue
        events.append(
            {
                "origin": Origin.NEGATIVE.value,
                "objects": [neg.key],
                "kind": neg.kind,
                "fate": "kept",
                "pseudo_label": label.value,
            }
        )
        out.append(PseudoLabel(mask=mask, label=label, origin=Origin.NEGATIVE, sources=(neg.key,)))
    n_blobs = int(rng.poisson(settings.background_rate)) if settings.background_rate > 0 else 0
    if n_blobs:
        taken = np.zeros((h, w), bool)
        for o in (*occ, *frame.negatives):
            taken |= o.mask
        for _ in range(n_blobs):
            mask = _blob(rng, h, w, taken)
            label = PLATFORM_LABELS[_pick(settings.spurious_labels, float(rng.random()))]
            if mask.sum() < max(min_px, 1):
                continue
            events.append(
                {
                    "origin": Origin.BACKGROUND.value,
                    "objects": [],
                    "fate": "kept",
                    "pseudo_label": label.value,
                    "area_px": int(mask.sum()),
                }
            )
            out.append(PseudoLabel(mask=mask, label=label, origin=Origin.BACKGROUND, sources=()))
    order = rng.permutation(len(out))
    return FrameLabels(name=frame.name, labels=tuple(out[i] for i in order), events=tuple(events))


def _jitter(mask: np.ndarray, rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    if sigma_px <= 0:
        return mask
    dx, dy = (round(float(v)) for v in rng.normal(0.0, sigma_px, 2))
    return _shift(mask, dx, dy) if (dx or dy) else mask
