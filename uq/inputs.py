"""Checks on the arrays the two stages take: softmax scores, labels, flags, levels.

Every check names the argument and, for a bad row, the row index (0-based, in the
array as given) and says what would be valid. They return clean ``float64`` / ``int64``
/ ``bool`` copies so the statistics never see a surprising dtype.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from coglance.errors import CalibrationError

__all__ = [
    "NO_CLASS",
    "ROW_SUM_TOL",
    "check_class_names",
    "check_confidences",
    "check_correct",
    "check_labels",
    "check_level",
    "check_no_class_incorrect",
    "check_probs",
    "default_class_names",
]

RowName = Callable[[int], str]


def _row(r: int) -> str:
    return f"row {r}"


def _float_array(values: npt.ArrayLike, name: str, shape: str) -> npt.NDArray[np.float64]:
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name} must be a numeric {shape} array: {exc}") from exc


#: How far a softmax row may sum from 1 (float32 softmax and rounding in CSV files).
ROW_SUM_TOL = 1e-3


def check_level(value: object, name: str) -> float:
    """A probability level (α, δ, ε) strictly inside (0, 1)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise CalibrationError(f"{name} must be a number in (0, 1), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise CalibrationError(f"{name} must be strictly between 0 and 1, got {v!r}")
    return v


def check_probs(
    probs: npt.ArrayLike,
    *,
    name: str = "probs",
    n_classes: int | None = None,
    row_name: RowName = _row,
) -> npt.NDArray[np.float64]:
    """Softmax outputs, shape ``(n, K)``: finite, in [0, 1], rows summing to 1.

    Returns a ``float64`` array of shape ``(n, K)``.
    """
    p = _float_array(probs, name, "(n, K)")
    if p.ndim != 2:
        raise CalibrationError(f"{name} must have shape (n, K), got shape {p.shape}")
    if p.shape[1] < 2:
        raise CalibrationError(f"{name} needs at least 2 classes (columns), got {p.shape[1]}")
    if n_classes is not None and p.shape[1] != n_classes:
        raise CalibrationError(
            f"{name} has {p.shape[1]} columns but the calibration has {n_classes} classes"
        )
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise CalibrationError(
            f"{name} {row_name(row)} is not finite ({p[row].tolist()}); every entry must be a "
            "probability in [0, 1]"
        )
    bad = ((p < 0.0) | (p > 1.0)).any(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise CalibrationError(
            f"{name} {row_name(row)} has an entry outside [0, 1] ({p[row].tolist()})"
        )
    sums = p.sum(axis=1)
    bad = np.abs(sums - 1.0) > ROW_SUM_TOL
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise CalibrationError(
            f"{name} {row_name(row)} sums to {sums[row]:.6g}; each row must be a softmax vector "
            f"summing to 1 (within {ROW_SUM_TOL:g})"
        )
    return p


#: Label of a sample that has no true class: a prediction of something that is not
#: there (a false-positive mask or box). Such a sample is always an error in stage 1
#: and takes no part in the conformal stage or in coverage.
NO_CLASS = -1


def check_labels(
    labels: npt.ArrayLike,
    n: int,
    n_classes: int,
    *,
    name: str = "labels",
    row_name: RowName = _row,
    allow_no_class: bool = False,
) -> npt.NDArray[np.int64]:
    """True class indices, shape ``(n,)``, integers in ``0 .. K-1``; returns ``int64``.

    With ``allow_no_class``, :data:`NO_CLASS` (``-1``) is accepted too.
    """
    a = np.asarray(labels)
    if a.shape != (n,):
        raise CalibrationError(f"{name} must have shape ({n},) to match probs, got {a.shape}")
    if a.dtype.kind == "b" or a.dtype.kind not in "iuf":
        raise CalibrationError(f"{name} must be integer class indices, got dtype {a.dtype}")
    if a.dtype.kind == "f":
        whole = np.isfinite(a) & (a == np.round(a))
        if not whole.all():
            row = int(np.flatnonzero(~whole)[0])
            raise CalibrationError(
                f"{name} {row_name(row)} is {a[row]!r}; labels must be integers in "
                f"0..{n_classes - 1}"
            )
    out = a.astype(np.int64)
    low = NO_CLASS if allow_no_class else 0
    bad = (out < low) | (out >= n_classes)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        valid = f"0..{n_classes - 1}" + (" or -1 (no true class)" if allow_no_class else "")
        raise CalibrationError(
            f"{name} {row_name(row)} is {out[row]}; labels must be integers in {valid}"
        )
    return out


def check_no_class_incorrect(
    labels: npt.NDArray[np.int64],
    correct: npt.NDArray[np.bool_],
    *,
    name: str = "correct",
    row_name: RowName = _row,
) -> None:
    """A sample with no true class (label ``-1``) cannot be flagged correct."""
    bad = (labels == NO_CLASS) & correct
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise CalibrationError(
            f"{name} {row_name(row)} is true but its label is -1 (no true class); a prediction "
            "of nothing real is always an error"
        )


def check_correct(
    correct: npt.ArrayLike, n: int, *, name: str = "correct", row_name: RowName = _row
) -> npt.NDArray[np.bool_]:
    """Correctness flags, shape ``(n,)``: booleans or 0/1; returns ``bool``."""
    a = np.asarray(correct)
    if a.shape != (n,):
        raise CalibrationError(f"{name} must have shape ({n},), got {a.shape}")
    if a.dtype.kind == "b":
        return a.copy()
    if a.dtype.kind not in "iuf":
        raise CalibrationError(f"{name} must be booleans or 0/1, got dtype {a.dtype}")
    ok = (a == 0) | (a == 1)
    if not ok.all():
        row = int(np.flatnonzero(~ok)[0])
        raise CalibrationError(
            f"{name} {row_name(row)} is {a[row]!r}; flags must be 0/1 or booleans"
        )
    return a.astype(bool)


def check_confidences(
    confidences: npt.ArrayLike, *, name: str = "confidences"
) -> npt.NDArray[np.float64]:
    """Confidences (max softmax), shape ``(n,)``, finite, in [0, 1]; returns ``float64``."""
    c = _float_array(confidences, name, "(n,)")
    if c.ndim != 1:
        raise CalibrationError(f"{name} must have shape (n,), got {c.shape}")
    bad = ~(np.isfinite(c) & (c >= 0.0) & (c <= 1.0))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise CalibrationError(f"{name} row {row} is {float(c[row])!r}; confidences lie in [0, 1]")
    return c


def default_class_names(n_classes: int) -> tuple[str, ...]:
    """``("0", "1", …)`` for callers that have no names."""
    return tuple(str(i) for i in range(n_classes))


def check_class_names(names: Sequence[str] | None, n_classes: int) -> tuple[str, ...]:
    """``n_classes`` distinct non-empty strings (or the defaults when ``None``)."""
    if names is None:
        return default_class_names(n_classes)
    if isinstance(names, str):
        raise CalibrationError(
            f"class_names must be a sequence of strings, got the string {names!r}"
        )
    out = tuple(names)
    if len(out) != n_classes:
        raise CalibrationError(
            f"class_names has {len(out)} names but the scores have {n_classes} classes"
        )
    for i, s in enumerate(out):
        if not isinstance(s, str) or not s.strip():
            raise CalibrationError(f"class_names[{i}] must be a non-empty string, got {s!r}")
    if len(set(out)) != len(out):
        raise CalibrationError(f"class_names must be distinct, got {list(out)}")
    return out
