"""Reports: the paper's tables in Markdown and the risk-vs-threshold figure."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from coglance.uq.evaluation import evaluate
from coglance.uq.report import markdown_report, risk_figure, write_report
from coglance.uq.two_stage import TwoStage, calibrate
from tests.uq.conftest import ALLOCATION, FIXED_TIME

REPO = Path(__file__).resolve().parents[2]


def test_markdown_has_the_papers_tables(cifar_model: TwoStage, cifar_scores) -> None:
    p, y = cifar_scores
    ev = evaluate(cifar_model, p[4000:], y[4000:])
    md = markdown_report(cifar_model, evaluation=ev)
    for heading in (
        "**Calibration setup**",
        "**Risk-controlled stage (selective abstention)**",
        "**Coverage-controlled stage (split conformal, LAC)**",
        "**Empirical validation (test split)**",
        "**Per true class (test split)**",
    ):
        assert heading in md
    r = cifar_model.risk
    assert f"| Threshold λ̂ | {r.lambda_hat:.4f} |" in md
    assert f"| Worst-case upper bound R̂⁺(λ̂) | {r.risk_upper_bound:.4f} |" in md
    assert f"| Calibration fraction | {4000 / 10000:.2f} |" in md
    assert f"| Risk-controlled | {ev.n_certified} |" in md
    assert "| `truck` |" in md


def test_evaluation_counts(cifar_model: TwoStage, cifar_scores) -> None:
    p, y = cifar_scores
    ev = evaluate(cifar_model, p[4000:], y[4000:])
    cert = p[4000:].max(axis=1) >= cifar_model.lambda_hat
    assert ev.n_certified == cert.sum() and ev.n_abstained == (~cert).sum()
    assert ev.certified_accuracy == (p[4000:].argmax(1) == y[4000:])[cert].mean()
    sets = cifar_model.conformal.sets(p[4000:])
    assert ev.coverage == sets[np.arange(6000), y[4000:]][~cert].mean()
    assert ev.mean_set_size == sets[~cert].sum(axis=1).mean()
    assert sum(b.n for b in ev.per_class) == 6000


def test_report_of_a_calibration_that_certifies_nothing_says_so() -> None:
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(3), size=100)
    m = calibrate(
        p,
        rng.integers(0, 3, 100),
        np.zeros(100, bool),
        alpha=0.1,
        delta=0.1,
        class_names=ALLOCATION,
        now=FIXED_TIME,
    )
    md = markdown_report(m)
    assert "✗ — no threshold certifies" in md and "| Threshold λ̂ | — |" in md
    assert "no test split" in md


def test_figure_and_report_files(cifar_model: TwoStage, tmp_path: Path) -> None:
    png = risk_figure(cifar_model, tmp_path / "r.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    md, png2 = write_report(cifar_model, tmp_path / "rep")
    assert "![Risk-controlled selective abstention](risk.png)" in md.read_text()
    assert png2.exists()


def test_matplotlib_is_imported_only_when_a_figure_is_drawn() -> None:
    code = (
        "import sys, uq, uq.report, uq.two_stage, uq.artifact; "
        "assert 'matplotlib' not in sys.modules, 'imported eagerly'"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
