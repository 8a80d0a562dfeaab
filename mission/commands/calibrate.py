"""``coglance calibrate SCORES``: calibrate the two-stage scheme and write an artifact."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register", "run"]


def _number(text: str, *, closed_low: bool) -> float:
    """A number in [0, 1) (``closed_low``) or (0, 1), for argparse."""
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from exc
    low_ok = v >= 0.0 if closed_low else v > 0.0
    if not (low_ok and v < 1.0):
        raise argparse.ArgumentTypeError(f"{v} is not in {'[0' if closed_low else '(0'}, 1)")
    return v


def _fraction(text: str) -> float:
    return _number(text, closed_low=True)


def _level(text: str) -> float:
    return _number(text, closed_low=False)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "calibrate",
        help="calibrate risk-controlled abstention + conformal sets from a score file",
        description=(
            "Read softmax scores with true labels (SCORES: .npz with probs, labels[, "
            "class_names, correct] or .csv with p_<class>… ,label[,correct] columns), "
            "optionally hold out a seeded random test split, calibrate stage 1 (threshold "
            "λ̂ with R̂⁺(λ̂) ≤ α at confidence 1-δ) and stage 2 (split conformal q̂ at "
            "miscoverage ε on the samples below λ̂), and write the calibration artifact "
            "JSON. With --report DIR also write report.md (the paper's tables) and risk.png."
        ),
    )
    p.add_argument("scores", type=Path, metavar="SCORES", help="score file (.npz or .csv)")
    p.add_argument("--alpha", type=_level, required=True, help="risk tolerance of certified labels")
    p.add_argument("--delta", type=_level, default=0.1, help="failure probability (default 0.1)")
    p.add_argument(
        "--epsilon", type=_level, default=None, help="conformal miscoverage (default: alpha)"
    )
    p.add_argument("--out", type=Path, required=True, metavar="ARTIFACT.json")
    p.add_argument("--report", type=Path, default=None, metavar="DIR", help="write a report here")
    p.add_argument(
        "--test-fraction",
        type=_fraction,
        default=0.0,
        metavar="F",
        help="hold out this fraction as a test split for the empirical tables (default 0)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the test split (default 0)")
    p.add_argument(
        "--min-support",
        type=int,
        default=None,
        metavar="N",
        help="skip thresholds retaining fewer calibration samples (default 25)",
    )
    grid = p.add_mutually_exclusive_group()
    grid.add_argument(
        "--grid-step", type=float, default=None, help="threshold grid spacing (default 0.001)"
    )
    grid.add_argument(
        "--unique-grid",
        action="store_true",
        help="scan the distinct calibration confidences instead of a fixed grid",
    )
    p.add_argument(
        "--class-conditional",
        action="store_true",
        help="calibrate one conformal quantile per class (Mondrian)",
    )
    p.add_argument(
        "--objectness",
        default=None,
        metavar="ARRAY",
        help="threshold objectness × max softmax in stage 1, the objectness read from this "
        "array (.npz) or column (.csv), e.g. 'confidence' from coglance eval "
        "--export-scores; default: the max softmax alone",
    )
    p.add_argument(
        "--top-label",
        default=None,
        metavar="CLASS",
        help="label-conditional: calibrate (and test) only on the predictions whose most "
        "probable class is CLASS, so stage 1 bounds the error of certified CLASS claims "
        "(e.g. person among many distractors); the artifact certifies only those",
    )
    p.add_argument(
        "--class-names",
        default=None,
        metavar="A,B,…",
        help="comma-separated class names, overriding the file's",
    )
    add_json_flag(p)
    p.set_defaults(func=run)


def _summary(model: Any, evaluation: Any, artifact: Path, report: Path | None) -> dict[str, Any]:
    from coglance.uq.artifact import to_dict

    d = to_dict(model)
    s1 = {k: v for k, v in d["stage1"].items() if k != "curve"}
    out: dict[str, Any] = {
        "artifact": str(artifact),
        "report": None if report is None else str(report),
        "class_names": d["class_names"],
        "n_calibration": d["data"]["n"],
        "n_no_class": d["data"]["n_no_class"],
        "top_label": d["data"]["top_label"],
        "stage1": s1,
        "stage2": d["stage2"],
        "explanation": model.risk.explain(),
        "test": None,
    }
    if evaluation is not None:
        e = evaluation
        out["test"] = {
            "n": e.n,
            "n_certified": e.n_certified,
            "n_abstained": e.n_abstained,
            "certified_accuracy": e.certified_accuracy,
            "certified_error": e.certified_error,
            "coverage": e.coverage,
            "n_no_class": e.n_no_class,
            "n_no_class_certified": e.n_no_class_certified,
            "mean_set_size": e.mean_set_size,
            "per_class": [
                {
                    "class": b.name,
                    "n": b.n,
                    "retained_fraction": b.retained_fraction,
                    "accuracy": b.accuracy,
                    "coverage": b.coverage,
                }
                for b in e.per_class
            ],
        }
    return out


def _num(x: float | None, digits: int = 4) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _text(s: dict[str, Any]) -> str:
    s1, s2 = s["stage1"], s["stage2"]
    n = s["n_calibration"]
    q = "+inf (full sets)" if s2["q_hat"] is None else f"{s2['q_hat']:.4f}"
    lines = [
        f"calibrated {len(s['class_names'])} classes on {n} samples"
        + (f" ({s['n_no_class']} with no true class)" if s["n_no_class"] else "")
        + (f", only those most probably {s['top_label']!r}" if s["top_label"] else "")
        + f" -> {s['artifact']}",
        f"  stage 1   alpha={s1['alpha']:g} delta={s1['delta']:g}: {s['explanation']}",
        f"  stage 2   epsilon={s2['epsilon']:g} on {s2['n']} abstained samples: k={s2['rank_k']}, "
        f"q_hat={q}" + (" (per class)" if s2["class_conditional"] else ""),
    ]
    t = s["test"]
    if t is not None:
        lines.append(
            f"  test      {t['n']} samples: {t['n_certified']} certified "
            f"(error {_num(t['certified_error'])}), {t['n_abstained']} abstained "
            f"(coverage {_num(t['coverage'])}, mean set size {_num(t['mean_set_size'], 2)})"
        )
    if s["report"]:
        lines.append(f"  report    {s['report']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from coglance.errors import CalibrationError
    from coglance.uq.artifact import save
    from coglance.uq.evaluation import evaluate
    from coglance.uq.risk import DEFAULT_MIN_SUPPORT, default_grid
    from coglance.uq.scores import load_scores, split_scores
    from coglance.uq.two_stage import calibrate

    names = None
    if args.class_names is not None:
        names = [x.strip() for x in args.class_names.split(",")]
    scores = load_scores(args.scores, class_names=names, objectness=args.objectness)
    if args.top_label is not None:
        if args.top_label not in scores.class_names:
            raise CalibrationError(
                f"{args.scores}: --top-label {args.top_label!r} is not one of the classes "
                f"{list(scores.class_names)}"
            )
        top = np.argmax(scores.probs, axis=1)
        rows = np.flatnonzero(top == scores.class_names.index(args.top_label))
        scores = scores.subset(rows)
    cal, test = split_scores(scores, args.test_fraction, seed=args.seed)
    min_support = DEFAULT_MIN_SUPPORT if args.min_support is None else args.min_support
    grid: Any = None
    if args.unique_grid:
        grid = "unique"
    elif args.grid_step is not None:
        grid = default_grid(args.grid_step)
    if len(cal) < min_support:
        raise CalibrationError(
            f"{args.scores}: {len(cal)} calibration samples after holding out "
            f"{0 if test is None else len(test)} for the test split; stage 1 needs at least "
            f"min_support={min_support}"
        )
    model = calibrate(
        cal.probs,
        cal.labels,
        cal.correct,
        alpha=args.alpha,
        delta=args.delta,
        epsilon=args.epsilon,
        class_names=cal.class_names,
        grid=grid,
        min_support=min_support,
        class_conditional=args.class_conditional,
        objectness=cal.objectness,
        top_label=args.top_label,
    )
    artifact = save(model, args.out)
    evaluation = None
    if test is not None:
        evaluation = evaluate(model, test.probs, test.labels, test.correct, test.objectness)
    report = None
    if args.report is not None:
        from coglance.uq.report import write_report

        report, _ = write_report(
            model, args.report, evaluation=evaluation, title=f"Calibration of {args.scores.name}"
        )
    s = _summary(model, evaluation, artifact, report)
    emit(args, s, _text(s))
    return 0
