"""Calibration reports: the paper's tables as Markdown, the risk curve as a PNG.

:func:`markdown_report` renders the tables of the paper's UQ appendix — calibration
setup, selective-abstention results, the coverage-controlled stage, empirical results
on a test split, and the per-class retained fraction and accuracy. :func:`risk_figure`
draws the risk-vs-threshold plot: empirical error ``R̂(λ)``, the upper bound
``R̂⁺(λ)``, the fraction retained, the target ``α`` and ``λ̂``. matplotlib is imported
only inside :func:`risk_figure` (and never through pyplot: no global state, no GUI).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from coglance.errors import CalibrationError
from coglance.uq.evaluation import Evaluation
from coglance.uq.two_stage import TwoStage

__all__ = ["markdown_report", "risk_figure", "write_report"]


def _f(x: float | None, digits: int = 4) -> str:
    if x is None:
        return "—"
    if math.isinf(x):
        return "+∞"
    return f"{x:.{digits}f}"


def _pct(k: int, n: int) -> str:
    return f"{k} ({100.0 * k / n:.1f} %)" if n else f"{k}"


def _mark(ok: bool | None) -> str:
    return "" if ok is None else (" ✓" if ok else " ✗")


def _table(title: str, rows: list[tuple[str, str]]) -> list[str]:
    out = [f"| {title} | |", "|---|---:|"]
    out += [f"| {k} | {v} |" for k, v in rows]
    return [*out, ""]


def markdown_report(
    model: TwoStage,
    *,
    evaluation: Evaluation | None = None,
    title: str = "Two-stage calibration",
    figure: str | None = None,
) -> str:
    """The calibration (and optionally its test-split evaluation) as Markdown tables.

    Parameters
    ----------
    model
        The calibrated scheme.
    evaluation
        Figures on a held-out split (:func:`uq.evaluation.evaluate`), if any.
    title
        Top heading.
    figure
        Relative path of the risk figure to embed, if one was written.
    """
    r = model.risk
    c = model.conformal
    n_cal = r.n_calibration
    n_test = evaluation.n if evaluation is not None else 0
    lines = [f"# {title}", ""]
    setup = [
        ("Classes", ", ".join(f"`{x}`" for x in model.class_names)),
        ("Calibration samples", str(n_cal)),
        ("Test samples", str(n_test) if evaluation is not None else "— (no test split)"),
    ]
    if evaluation is not None:
        setup.insert(1, ("Calibration fraction", f"{n_cal / (n_cal + n_test):.2f}"))
    setup += [
        (
            "Correct means",
            "argmax = label" if model.correct_source == "argmax" else "the given flags",
        ),
        (
            "Stage-1 score",
            "max softmax" if model.score == "max_prob" else "objectness × max softmax",
        ),
        ("Samples with no true class (label −1, always errors)", str(model.n_no_class)),
        (
            "Predictions calibrated on",
            "all"
            if model.top_label is None
            else f"only those most probably `{model.top_label}` (label-conditional)",
        ),
        (
            "Threshold grid",
            f"{r.curve.grid.size} points ({r.grid_kind}), "
            f"{r.curve.grid[0]:.4g} … {r.curve.grid[-1]:.4g}",
        ),
        ("Minimum support n(λ)", str(r.min_support)),
        ("Calibration data SHA-256", f"`{model.data_sha256[:16]}…`"),
        ("Created (UTC)", model.created_utc.strftime("%Y-%m-%d %H:%M:%S")),
    ]
    lines += _table("**Calibration setup**", setup)

    stage1 = [
        ("Target error rate α", f"{r.alpha:.3f}"),
        ("Failure probability δ", f"{r.delta:.3f}"),
        ("Threshold λ̂", _f(r.lambda_hat)),
        ("Empirical error R̂(λ̂)", _f(r.empirical_risk)),
        ("Worst-case upper bound R̂⁺(λ̂)", _f(r.risk_upper_bound)),
        (
            "Guarantee satisfied R̂⁺(λ̂) ≤ α",
            "✓" if r.certifies else "✗ — no threshold certifies; everything abstains",
        ),
        ("Calibration samples retained (risk-ctrl.)", _pct(r.n_retained, n_cal)),
        ("Calibration samples abstained (cov.-ctrl.)", _pct(r.n_abstained, n_cal)),
    ]
    lines += _table("**Risk-controlled stage (selective abstention)**", stage1)
    lines += [f"_{r.explain()}_", ""]

    stage2 = [
        ("Target miscoverage ε", f"{c.epsilon:.3f}"),
        ("Target coverage 1 − ε", f"{1 - c.epsilon:.3f}"),
        ("CP calibration samples", str(c.n)),
        ("Abstained without a true class (left out)", str(model.n_no_class_abstained)),
        ("Rank k = ⌈(n+1)(1−ε)⌉", str(c.rank_k)),
        ("Quantile q̂", _f(c.q_hat)),
        ("Softmax inclusion threshold 1 − q̂", _f(max(0.0, 1 - c.q_hat))),
        ("Class-conditional (Mondrian)", "yes" if c.class_conditional else "no"),
    ]
    lines += _table("**Coverage-controlled stage (split conformal, LAC)**", stage2)
    if c.class_conditional:
        assert c.class_n is not None and c.class_q_hat is not None
        lines += ["| class | n | q̂ |", "|---|---:|---:|"]
        for name, ny, qy in zip(model.class_names, c.class_n, c.class_q_hat, strict=True):
            lines.append(f"| `{name}` | {ny} | {_f(qy)} |")
        lines.append("")

    if evaluation is not None:
        e = evaluation
        err_ok = None if e.certified_error is None else e.certified_error <= r.alpha
        cov_ok = None if e.coverage is None else e.coverage >= 1 - c.epsilon
        lines += [
            "| **Empirical validation (test split)** | n | Frac. | Accuracy | Err. rate "
            "| Coverage | Mean set size |",
            "|---|---:|---:|---:|---:|---:|---:|",
            f"| Risk-controlled | {e.n_certified} | {_f(e.certified_fraction, 3)} | "
            f"{_f(e.certified_accuracy)}{_mark(err_ok)} | {_f(e.certified_error)}{_mark(err_ok)} "
            "| — | 1 |",
            f"| Coverage-controlled | {e.n_abstained} | "
            f"{_f(1 - e.certified_fraction if e.n else None, 3)} | — | — | "
            f"{_f(e.coverage)}{_mark(cov_ok)} | {_f(e.mean_set_size, 2)} |",
            "",
            f"Mean confidence of retained test samples: {_f(e.mean_confidence_certified, 3)}; "
            f"empty conformal sets: {e.n_empty_sets}; samples with no true class: "
            f"{e.n_no_class} ({e.n_no_class_certified} certified, each an error; the rest "
            "abstained, outside the coverage figure). ✓/✗: error ≤ α, coverage ≥ 1 − ε.",
            "",
            "| **Per true class (test split)** | n | retained fraction | accuracy (retained) "
            "| coverage (abstained) |",
            "|---|---:|---:|---:|---:|",
        ]
        for b in e.per_class:
            lines.append(
                f"| `{b.name}` | {b.n} | {_f(b.retained_fraction, 3)} | {_f(b.accuracy, 3)} | "
                f"{_f(b.coverage, 3)} |"
            )
        lines.append("")
    if figure is not None:
        lines += [f"![Risk-controlled selective abstention]({figure})", ""]
    return "\n".join(lines)


def risk_figure(model: TwoStage, path: str | Path, *, title: str | None = None) -> Path:
    """Write the risk-vs-threshold plot of stage 1 as a PNG.

    Blue: empirical error ``R̂(λ)``; orange: upper bound ``R̂⁺(λ)``; green dashed:
    fraction of calibration samples retained; red dashed: ``α``; black dotted: ``λ̂``.
    Thresholds retaining fewer than ``min_support`` samples (not tested) are shaded.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    r = model.risk
    g = r.curve.grid
    n = r.curve.n_retained
    has = n > 0
    fig = Figure(figsize=(6.4, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(g[has], r.curve.empirical_risk()[has], color="tab:blue", label="empirical error R̂(λ)")
    ax.plot(
        g[has], r.upper_bounds[has], color="tab:orange", label=f"upper bound R̂⁺(λ), δ={r.delta:g}"
    )
    ax.plot(g, r.curve.fraction_retained(), "--", color="tab:green", label="fraction retained")
    ax.axhline(r.alpha, linestyle="--", color="tab:red", label=f"α = {r.alpha:g}")
    untested = np.flatnonzero(n < r.min_support)
    if untested.size:
        ax.axvspan(g[untested[0]], g[-1], color="0.9", zorder=0, label=f"n(λ) < {r.min_support}")
    if r.lambda_hat is not None:
        ax.axvline(r.lambda_hat, linestyle=":", color="black", label=f"λ̂ = {r.lambda_hat:.4f}")
    ax.set_xlim(float(g[0]), float(g[-1]))
    ax.set_ylim(0.0, 1.0)
    ax.set_xlabel("confidence threshold λ")
    ax.set_ylabel("risk / fraction")
    ax.set_title(title or "Risk-controlled selective abstention")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    return out


def write_report(
    model: TwoStage,
    directory: str | Path,
    *,
    evaluation: Evaluation | None = None,
    title: str = "Two-stage calibration",
) -> tuple[Path, Path]:
    """Write ``report.md`` and ``risk.png`` into ``directory``; returns both paths."""
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        png = risk_figure(model, d / "risk.png")
        md = d / "report.md"
        md.write_text(markdown_report(model, evaluation=evaluation, title=title, figure=png.name))
    except OSError as exc:
        raise CalibrationError(f"{d}: cannot write the report ({exc.strerror or exc})") from exc
    return md, png
