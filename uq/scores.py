"""Score files: what ``coglance calibrate`` reads (softmax outputs with true labels).

Two formats (documented in docs/uq.md):

* ``.npz`` with arrays ``probs`` (``n × K`` floats, rows summing to 1), ``labels``
  (``n`` integers in ``0 .. K-1``, or ``-1`` = no true class, e.g. a false-positive
  mask; such rows cannot be flagged correct), optionally ``class_names`` (``K`` strings) and
  ``correct`` (``n`` booleans: stage-1 correctness when it is more than
  ``argmax == label``, e.g. mask IoU ≥ 0.5 and label correct). Other arrays are
  ignored unless named as the ``objectness`` (``n`` floats in [0, 1], the detector's
  score that the object is there at all; stage 1 then thresholds objectness × max
  softmax).
* ``.csv`` with a header row: probability columns ``p_<class>`` in class order
  (``p_0 … p_{K-1}``, or ``p_ground, p_either, p_both`` — the part after ``p_`` is the
  class name), a ``label`` column and optionally ``correct`` (0/1) and an
  ``objectness`` column (or the column named as the objectness), read only when asked.

Errors name the file and the row (CSV: the line number; NPZ: the 0-based row).
"""

from __future__ import annotations

import csv
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from coglance.errors import CalibrationError
from coglance.uq.inputs import (
    check_class_names,
    check_confidences,
    check_correct,
    check_labels,
    check_no_class_incorrect,
    check_probs,
)

__all__ = ["Scores", "ScoresFileError", "load_scores", "save_scores", "split_scores"]


class ScoresFileError(CalibrationError):
    """A score file is unreadable or holds invalid data (message names file and row)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class Scores:
    """Validated calibration inputs.

    Attributes
    ----------
    probs
        Softmax outputs, shape ``(n, K)``.
    labels
        True classes, shape ``(n,)``.
    class_names
        ``K`` names (``"0" …`` when the file gave none).
    correct
        Stage-1 correctness flags, shape ``(n,)``, or ``None`` for ``argmax == label``.
    objectness
        The detector's objectness per row, shape ``(n,)`` in ``[0, 1]``, or ``None``.
    """

    probs: npt.NDArray[np.float64]
    labels: npt.NDArray[np.int64]
    class_names: tuple[str, ...]
    correct: npt.NDArray[np.bool_] | None = None
    objectness: npt.NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        p = check_probs(self.probs)
        object.__setattr__(self, "probs", p)
        y = check_labels(self.labels, p.shape[0], p.shape[1], allow_no_class=True)
        object.__setattr__(self, "labels", y)
        object.__setattr__(self, "class_names", check_class_names(self.class_names, p.shape[1]))
        if self.correct is not None:
            ok = check_correct(self.correct, p.shape[0])
            check_no_class_incorrect(y, ok)
            object.__setattr__(self, "correct", ok)
        if self.objectness is not None:
            obj = check_confidences(self.objectness, name="objectness")
            if obj.shape != (p.shape[0],):
                raise CalibrationError(
                    f"objectness has shape {obj.shape}; expected ({p.shape[0]},), one per row"
                )
            object.__setattr__(self, "objectness", obj)

    def __len__(self) -> int:
        return int(self.labels.size)

    def subset(self, rows: npt.NDArray[np.int64]) -> Scores:
        return Scores(
            probs=self.probs[rows],
            labels=self.labels[rows],
            class_names=self.class_names,
            correct=None if self.correct is None else self.correct[rows],
            objectness=None if self.objectness is None else self.objectness[rows],
        )


def split_scores(
    scores: Scores, test_fraction: float, *, seed: int
) -> tuple[Scores, Scores | None]:
    """Random calibration/test split; ``round(test_fraction · n)`` rows go to the test.

    Returns ``(calibration, test)``; ``test`` is ``None`` when ``test_fraction`` is 0.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise CalibrationError(f"test fraction must be in [0, 1), got {test_fraction!r}")
    n = len(scores)
    n_test = round(test_fraction * n)
    if n_test == 0:
        return scores, None
    order = np.random.default_rng(seed).permutation(n)
    return scores.subset(np.sort(order[n_test:])), scores.subset(np.sort(order[:n_test]))


def _wrap(path: Path, exc: CalibrationError) -> ScoresFileError:
    return ScoresFileError(f"{path}: {exc}")


def _load_npz(path: Path, objectness: str | None) -> Scores:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ScoresFileError(f"{path}: not a readable .npz file ({exc})") from exc
    for key in ("probs", "labels"):
        if key not in arrays:
            raise ScoresFileError(
                f"{path}: missing array {key!r} (has {sorted(arrays)}); an .npz needs 'probs' "
                "(n x K) and 'labels' (n), optionally 'class_names' and 'correct'"
            )
    if objectness is not None and objectness not in arrays:
        raise ScoresFileError(
            f"{path}: no array {objectness!r} to read the objectness from (has {sorted(arrays)})"
        )
    names = arrays.get("class_names")
    try:
        return Scores(
            probs=arrays["probs"],
            labels=arrays["labels"],
            class_names=None if names is None else tuple(str(s) for s in names.tolist()),  # type: ignore[arg-type]
            correct=arrays.get("correct"),
            objectness=None if objectness is None else arrays[objectness],
        )
    except CalibrationError as exc:
        raise _wrap(path, exc) from exc


def _load_csv(path: Path, objectness: str | None) -> Scores:
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScoresFileError(f"{path}: cannot read ({exc})") from exc
    if not rows:
        raise ScoresFileError(f"{path}: empty file; expected a header p_0,…,p_K-1,label")
    header = [h.strip() for h in rows[0]]
    prob_cols = [i for i, h in enumerate(header) if h.startswith("p_")]
    if len(prob_cols) < 2 or "label" not in header:
        raise ScoresFileError(
            f"{path}: header {header} needs at least two p_<class> columns and a 'label' "
            "column (optionally 'correct')"
        )
    known = ("label", "correct", "objectness") + (() if objectness is None else (objectness,))
    unknown = [h for h in header if not h.startswith("p_") and h not in known]
    if unknown:
        raise ScoresFileError(
            f"{path}: unknown columns {unknown}; allowed: p_<class>, label, correct, "
            "objectness (read only when asked for)"
        )
    if objectness is not None and objectness not in header:
        raise ScoresFileError(f"{path}: no column {objectness!r} to read the objectness from")
    names = [header[i][2:] for i in prob_cols]
    i_label = header.index("label")
    i_correct = header.index("correct") if "correct" in header else None
    i_obj = None if objectness is None else header.index(objectness)
    body = [(no, r) for no, r in enumerate(rows[1:], start=2) if any(c.strip() for c in r)]
    if not body:
        raise ScoresFileError(f"{path}: no data rows after the header")
    lines = [no for no, _ in body]
    probs = np.empty((len(body), len(prob_cols)))
    labels = np.empty(len(body), dtype=np.int64)
    correct = None if i_correct is None else np.empty(len(body), dtype=bool)
    obj_values = None if i_obj is None else np.empty(len(body))
    for r, (line_no, cells) in enumerate(body):
        if len(cells) != len(header):
            raise ScoresFileError(
                f"{path}: line {line_no} has {len(cells)} fields, the header has {len(header)}"
            )
        try:
            probs[r] = [float(cells[i]) for i in prob_cols]
        except ValueError as exc:
            raise ScoresFileError(f"{path}: line {line_no}: a probability is not a number") from exc
        try:
            labels[r] = int(cells[i_label])
        except ValueError as exc:
            raise ScoresFileError(
                f"{path}: line {line_no}: label {cells[i_label]!r} is not an integer class index"
            ) from exc
        if correct is not None:
            assert i_correct is not None
            v = cells[i_correct].strip().lower()
            if v not in ("0", "1", "true", "false"):
                raise ScoresFileError(
                    f"{path}: line {line_no}: correct {cells[i_correct]!r} must be 0/1 or "
                    "true/false"
                )
            correct[r] = v in ("1", "true")
        if obj_values is not None:
            assert i_obj is not None
            try:
                obj_values[r] = float(cells[i_obj])
            except ValueError as exc:
                raise ScoresFileError(
                    f"{path}: line {line_no}: objectness {cells[i_obj]!r} is not a number"
                ) from exc

    def line(r: int) -> str:
        return f"line {lines[r]}"

    try:
        check_probs(probs, row_name=line)
        check_labels(labels, len(body), len(names), row_name=line, allow_no_class=True)
        if correct is not None:
            check_no_class_incorrect(labels, correct, row_name=line)
        return Scores(
            probs=probs,
            labels=labels,
            class_names=tuple(names),
            correct=correct,
            objectness=obj_values,
        )
    except CalibrationError as exc:
        raise _wrap(path, exc) from exc


def load_scores(
    path: str | Path,
    *,
    class_names: Sequence[str] | None = None,
    objectness: str | None = None,
) -> Scores:
    """Read an ``.npz`` or ``.csv`` score file; ``class_names`` overrides the file's.

    ``objectness`` names the array (``.npz``) or column (``.csv``) that holds each row's
    objectness; without it none is read.
    """
    p = Path(path)
    if not p.is_file():
        raise ScoresFileError(f"{p}: no such file")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        scores = _load_npz(p, objectness)
    elif suffix == ".csv":
        scores = _load_csv(p, objectness)
    else:
        raise ScoresFileError(f"{p}: unknown score format {suffix!r}; use .npz or .csv")
    if class_names is None:
        return scores
    try:
        return Scores(
            probs=scores.probs,
            labels=scores.labels,
            class_names=tuple(class_names),
            correct=scores.correct,
            objectness=scores.objectness,
        )
    except CalibrationError as exc:
        raise _wrap(p, exc) from exc


def save_scores(
    path: str | Path,
    probs: npt.ArrayLike,
    labels: npt.ArrayLike,
    *,
    class_names: Sequence[str] | None = None,
    correct: npt.ArrayLike | None = None,
    objectness: npt.ArrayLike | None = None,
) -> Path:
    """Write a score file (``.npz`` or ``.csv`` by suffix) that :func:`load_scores` reads."""
    p = Path(path)
    s = Scores(
        probs=np.asarray(probs, dtype=np.float64),
        labels=np.asarray(labels),
        class_names=class_names,  # type: ignore[arg-type]
        correct=None if correct is None else np.asarray(correct),
        objectness=None if objectness is None else np.asarray(objectness, dtype=np.float64),
    )
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix.lower() == ".npz":
            arrays: dict[str, npt.NDArray[np.generic]] = {
                "probs": s.probs,
                "labels": s.labels,
                "class_names": np.array(s.class_names),
            }
            if s.correct is not None:
                arrays["correct"] = s.correct
            if s.objectness is not None:
                arrays["objectness"] = s.objectness
            np.savez(p, **arrays)  # type: ignore[arg-type]
        elif p.suffix.lower() == ".csv":
            with p.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(
                    [f"p_{c}" for c in s.class_names]
                    + ["label"]
                    + ([] if s.correct is None else ["correct"])
                    + ([] if s.objectness is None else ["objectness"])
                )
                for i in range(len(s)):
                    row = [repr(float(x)) for x in s.probs[i]] + [str(int(s.labels[i]))]
                    if s.correct is not None:
                        row.append("1" if s.correct[i] else "0")
                    if s.objectness is not None:
                        row.append(repr(float(s.objectness[i])))
                    w.writerow(row)
        else:
            raise ScoresFileError(f"{p}: unknown score format {p.suffix!r}; use .npz or .csv")
    except OSError as exc:
        raise ScoresFileError(f"{p}: cannot write ({exc.strerror})") from exc
    return p
