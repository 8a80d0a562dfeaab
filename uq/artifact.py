"""Calibration artifacts: a :class:`~uq.two_stage.TwoStage` as an auditable JSON file.

The file holds everything needed to use, reproduce and audit a calibration: the
levels, the whole stage-1 curve (grid, ``n(λ)``, ``k(λ)``), the chosen operating point,
stage 2's quantile(s), class names, sample counts, a digest of the calibration data,
when and with which library versions it was made. The schema is in docs/uq.md
("Uncertainty quantification", *Artifact*).

Loading re-derives what can be re-derived — ``λ̂``, ``R̂(λ̂)``, ``R̂⁺(λ̂)`` from the
stored curve, ``k`` from ``n`` and ``ε`` — and refuses a file whose stored figures do
not follow from its own data, a file from a newer schema, missing or mistyped
fields, and (when the caller says which classes it expects) other class names.
Floats are written with ``repr`` precision, so ``save`` → ``load`` round-trips exactly.
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from coglance.errors import CalibrationError
from coglance.uq.conformal import ConformalCalibration
from coglance.uq.risk import RiskCalibration, RiskCurve
from coglance.uq.two_stage import HASH_SCHEME, SCORE_MAX_PROB, SCORES, TwoStage

__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "ArtifactError",
    "from_dict",
    "load",
    "save",
    "to_dict",
]

FORMAT = "coglance-uq-calibration"
#: 2 added ``data.n_no_class`` and ``stage2.n_no_class`` (samples labelled -1, "no true
#: class"); schema-1 files are still read (both counts 0).
SCHEMA_VERSION = 2
_REL_TOL = 1e-12


class ArtifactError(CalibrationError):
    """A calibration artifact is unreadable, inconsistent or not the one expected.

    Parameters
    ----------
    message
        What is wrong and what would be valid.
    path
        The artifact file, if known.
    field
        Dotted key path inside the JSON (``stage1.lambda_hat``).
    """

    def __init__(self, message: str, *, path: object = None, field: str | None = None) -> None:
        self.path = None if path is None else str(path)
        self.field = field
        where = ": ".join(x for x in (self.path, field) if x)
        super().__init__(f"{where}: {message}" if where else message)


def _num(x: float) -> float | None:
    """JSON has no infinity: +∞ is written as null."""
    return None if math.isinf(x) else float(x)


def to_dict(model: TwoStage) -> dict[str, Any]:
    """The artifact as plain JSON-ready data."""
    r = model.risk
    c = model.conformal
    per_class = None
    if c.class_conditional:
        assert c.class_n is not None and c.class_rank_k is not None
        assert c.class_q_hat is not None
        per_class = [
            {"class": name, "n": ny, "rank_k": ky, "q_hat": _num(qy)}
            for name, ny, ky, qy in zip(
                model.class_names, c.class_n, c.class_rank_k, c.class_q_hat, strict=True
            )
        ]
    return {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "created_utc": model.created_utc.astimezone(UTC).isoformat().replace("+00:00", "Z"),
        "versions": dict(model.versions),
        "class_names": list(model.class_names),
        "data": {
            "n": r.n_calibration,
            "n_classes": model.n_classes,
            "sha256": model.data_sha256,
            "hash_scheme": HASH_SCHEME,
            "correct_source": model.correct_source,
            "n_no_class": model.n_no_class,
            "top_label": model.top_label,
        },
        "stage1": {
            "alpha": r.alpha,
            "delta": r.delta,
            "min_support": r.min_support,
            "grid_kind": r.grid_kind,
            "certifies": r.certifies,
            "lambda_hat": r.lambda_hat,
            "empirical_risk": r.empirical_risk,
            "risk_upper_bound": r.risk_upper_bound,
            "n_retained": r.n_retained,
            "n_errors": r.n_errors,
            "n_abstained": r.n_abstained,
            "score": model.score,
            "first_failure_lambda": r.first_failure_lambda,
            "curve": {
                "grid": r.curve.grid.tolist(),
                "n_retained": r.curve.n_retained.tolist(),
                "n_errors": r.curve.n_errors.tolist(),
            },
        },
        "stage2": {
            "epsilon": c.epsilon,
            "n": c.n,
            "n_no_class": model.n_no_class_abstained,
            "rank_k": c.rank_k,
            "q_hat": _num(c.q_hat),
            "class_conditional": c.class_conditional,
            "per_class": per_class,
        },
    }


def save(model: TwoStage, path: str | Path) -> Path:
    """Write ``model`` to ``path`` as JSON (parent directories created)."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(to_dict(model), indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        raise ArtifactError(f"cannot write the artifact: {exc.strerror}", path=p) from exc
    return p


def load(path: str | Path, *, class_names: list[str] | tuple[str, ...] | None = None) -> TwoStage:
    """Read and verify an artifact.

    Parameters
    ----------
    path
        The JSON file.
    class_names
        The classes the caller's model predicts, in index order; the artifact must
        have exactly these (``None`` accepts any).

    Raises
    ------
    ArtifactError
        Unreadable, not an artifact, a newer schema, missing/mistyped fields, figures
        that do not follow from the stored curve, or other class names.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ArtifactError(f"cannot read the artifact: {exc.strerror}", path=p) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ArtifactError(
            f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", path=p
        ) from exc
    return from_dict(data, class_names=class_names, path=p)


class _Reader:
    """Typed access to a JSON object that names the key path in every error."""

    def __init__(self, data: object, where: str, path: Path | None) -> None:
        self.where = where
        self.path = path
        if not isinstance(data, dict):
            self.fail(f"must be a JSON object, got {type(data).__name__}")
        self.data: dict[str, Any] = data  # type: ignore[assignment]

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, message: str, key: str | None = None) -> None:
        field = self._key(key) if key else (self.where or None)
        raise ArtifactError(message, path=self.path, field=field)

    def raw(self, key: str) -> Any:
        if key not in self.data:
            self.fail("missing field", key)
        return self.data[key]

    def number(self, key: str, *, nullable: bool = False) -> float | None:
        v = self.raw(key)
        if v is None and nullable:
            return None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            self.fail(f"must be a finite number{' or null' if nullable else ''}, got {v!r}", key)
        return float(v)

    def integer(self, key: str, *, minimum: int = 0) -> int:
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            self.fail(f"must be an integer >= {minimum}, got {v!r}", key)
        return int(v)

    def string(self, key: str, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key)
        if not isinstance(v, str) or (choices is not None and v not in choices):
            want = f"one of {list(choices)}" if choices else "a string"
            self.fail(f"must be {want}, got {v!r}", key)
        return str(v)

    def boolean(self, key: str) -> bool:
        v = self.raw(key)
        if not isinstance(v, bool):
            self.fail(f"must be true or false, got {v!r}", key)
        return bool(v)

    def child(self, key: str) -> _Reader:
        return _Reader(self.raw(key), self._key(key), self.path)

    def array(self, key: str, kind: str) -> np.ndarray:
        v = self.raw(key)
        if not isinstance(v, list) or not v:
            self.fail("must be a non-empty list", key)
        ok = all(
            not isinstance(x, bool)
            and (isinstance(x, int) if kind == "int" else isinstance(x, int | float))
            for x in v
        )
        if not ok:
            self.fail(f"must be a list of {'integers' if kind == 'int' else 'numbers'}", key)
        return np.array(v, dtype=np.int64 if kind == "int" else np.float64)


def _close(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return math.isclose(a, b, rel_tol=_REL_TOL, abs_tol=1e-15)


def from_dict(
    data: object,
    *,
    class_names: list[str] | tuple[str, ...] | None = None,
    path: Path | None = None,
) -> TwoStage:
    """Rebuild and verify a :class:`TwoStage` from :func:`to_dict` data."""
    top = _Reader(data, "", path)
    fmt = top.raw("format")
    if fmt != FORMAT:
        top.fail(f"is {fmt!r}, not a Co-GLANCE calibration artifact ({FORMAT!r})", "format")
    version = top.integer("schema_version", minimum=1)
    if version > SCHEMA_VERSION:
        top.fail(
            f"is {version}: written by a newer Co-GLANCE; this version reads schema "
            f"{SCHEMA_VERSION} (upgrade, or recalibrate with this version)",
            "schema_version",
        )
    names_raw = top.raw("class_names")
    if (
        not isinstance(names_raw, list)
        or len(names_raw) < 2
        or not all(isinstance(s, str) and s for s in names_raw)
        or len(set(names_raw)) != len(names_raw)
    ):
        top.fail("must be a list of at least 2 distinct non-empty strings", "class_names")
    names = tuple(names_raw)
    if class_names is not None and tuple(class_names) != names:
        top.fail(
            f"are {list(names)} but the model predicts {list(class_names)} (same names in the "
            "same order needed); use the artifact calibrated for this model",
            "class_names",
        )
    created_raw = top.string("created_utc")
    try:
        created = datetime.fromisoformat(created_raw.replace("Z", "+00:00"))
    except ValueError:
        top.fail(f"must be an ISO 8601 time, got {created_raw!r}", "created_utc")
    if created.tzinfo is None:
        top.fail("must carry a timezone (…Z)", "created_utc")
    versions_raw = top.raw("versions")
    if not isinstance(versions_raw, dict) or not all(
        isinstance(v, str) for v in versions_raw.values()
    ):
        top.fail("must be an object of name → version strings", "versions")

    d = top.child("data")
    n_total = d.integer("n", minimum=1)
    if d.integer("n_classes", minimum=2) != len(names):
        d.fail(f"must equal the number of class_names ({len(names)})", "n_classes")
    digest = d.string("sha256")
    if len(digest) != 64 or any(ch not in "0123456789abcdef" for ch in digest):
        d.fail("must be a 64-digit lowercase hex SHA-256", "sha256")
    if d.string("hash_scheme") != HASH_SCHEME:
        d.fail(f"must be {HASH_SCHEME!r}", "hash_scheme")
    correct_source = d.string("correct_source", ("argmax", "given"))
    n_no_class = d.integer("n_no_class") if version >= 2 else 0
    top_label = None  # absent in artifacts written before label-conditional calibration
    if d.data.get("top_label") is not None:
        top_label = d.string("top_label", names)

    s1 = top.child("stage1")
    curve_r = s1.child("curve")
    grid = curve_r.array("grid", "float")
    n_ret = curve_r.array("n_retained", "int")
    n_err = curve_r.array("n_errors", "int")
    if not (grid.size == n_ret.size == n_err.size):
        curve_r.fail("grid, n_retained and n_errors must have the same length")
    if grid.size > 1 and not (np.diff(grid) > 0).all():
        curve_r.fail("must be strictly increasing", "grid")
    if (n_ret[0] > n_total) or (np.diff(n_ret) > 0).any() or (np.diff(n_err) > 0).any():
        curve_r.fail(f"counts must be non-increasing in λ and at most data.n={n_total}")
    if ((n_err < 0) | (n_err > n_ret)).any():
        curve_r.fail("needs 0 <= n_errors <= n_retained at every grid point", "n_errors")
    curve = RiskCurve(grid=grid, n_retained=n_ret, n_errors=n_err, n_total=n_total)
    try:
        risk = RiskCalibration.from_curve(
            curve,
            alpha=s1.number("alpha"),  # type: ignore[arg-type]
            delta=s1.number("delta"),  # type: ignore[arg-type]
            min_support=s1.integer("min_support", minimum=1),
            grid_kind=s1.string("grid_kind", ("fixed", "unique")),
        )
        score = s1.string("score", SCORES) if "score" in s1.data else SCORE_MAX_PROB
    except ArtifactError:
        raise
    except CalibrationError as exc:
        raise ArtifactError(str(exc), path=path, field="stage1") from exc
    checks: list[tuple[str, object, object, bool]] = [
        ("lambda_hat", s1.number("lambda_hat", nullable=True), risk.lambda_hat, False),
        ("empirical_risk", s1.number("empirical_risk", nullable=True), risk.empirical_risk, False),
        (
            "risk_upper_bound",
            s1.number("risk_upper_bound", nullable=True),
            risk.risk_upper_bound,
            False,
        ),
        ("certifies", s1.boolean("certifies"), risk.certifies, True),
        ("n_retained", s1.integer("n_retained"), risk.n_retained, True),
        ("n_errors", s1.integer("n_errors"), risk.n_errors, True),
        ("n_abstained", s1.integer("n_abstained"), risk.n_abstained, True),
        (
            "first_failure_lambda",
            s1.number("first_failure_lambda", nullable=True),
            risk.first_failure_lambda,
            False,
        ),
    ]
    for key, stored, derived, exact in checks:
        same = stored == derived if exact else _close(stored, derived)  # type: ignore[arg-type]
        if not same:
            s1.fail(
                f"is {stored!r} but the stored curve and levels give {derived!r}; the file was "
                "edited or is corrupt (recalibrate)",
                key,
            )

    s2 = top.child("stage2")
    n_no_class_abstained = s2.integer("n_no_class") if version >= 2 else 0
    cc = s2.boolean("class_conditional")
    q = s2.number("q_hat", nullable=True)
    per_class_raw = s2.raw("per_class")
    class_n = class_k = class_q = None
    if cc:
        if not isinstance(per_class_raw, list) or len(per_class_raw) != len(names):
            s2.fail(f"must list {len(names)} classes when class_conditional", "per_class")
        cn, ck, cq = [], [], []
        for i, entry in enumerate(per_class_raw):
            e = _Reader(entry, f"stage2.per_class[{i}]", path)
            if e.string("class") != names[i]:
                e.fail(f"must be {names[i]!r} (class_names order)", "class")
            cn.append(e.integer("n"))
            ck.append(e.integer("rank_k", minimum=1))
            qy = e.number("q_hat", nullable=True)
            cq.append(math.inf if qy is None else qy)
        class_n, class_k, class_q = tuple(cn), tuple(ck), tuple(cq)
    elif per_class_raw is not None:
        s2.fail("must be null when class_conditional is false", "per_class")
    try:
        conformal = ConformalCalibration(
            epsilon=s2.number("epsilon"),  # type: ignore[arg-type]
            n_classes=len(names),
            n=s2.integer("n"),
            rank_k=s2.integer("rank_k", minimum=1),
            q_hat=math.inf if q is None else q,
            class_conditional=cc,
            class_n=class_n,
            class_rank_k=class_k,
            class_q_hat=class_q,
        )
        return TwoStage(
            class_names=names,
            risk=risk,
            conformal=conformal,
            data_sha256=digest,
            correct_source=correct_source,
            created_utc=created.astimezone(UTC),
            versions=dict(versions_raw),
            n_no_class=n_no_class,
            n_no_class_abstained=n_no_class_abstained,
            score=score,
            top_label=top_label,
        )
    except ArtifactError:
        raise
    except CalibrationError as exc:
        raise ArtifactError(str(exc), path=path, field="stage2") from exc
