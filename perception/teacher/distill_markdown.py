"""The distillation report as Markdown: the paper's model-level and per-class tables."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from coglance.perception.teacher.quality import CLASS_NAMES

__all__ = ["render_markdown", "row_name"]

_METRICS = ("precision", "recall", "f1", "allocation_accuracy")
_HEAD = "| Precision | Recall | F1 | Alloc. acc. |"
_RULE = "|---:|---:|---:|---:|"


def row_name(kind: str, name: str) -> str:
    """Table row label for a teacher or student called ``name``."""
    if kind == "teacher":
        return "ground truth (exact teacher)" if name == "exact" else f"simulated VLM ({name})"
    if name == "exact":
        return "student ← ground truth (same budget)"
    return f"student ← {name}"


def _v(x: float | None) -> str:
    return "—" if x is None else f"{x:.3f}"


def _cell(value: float | None, interval: list[float] | None) -> str:
    if interval is None:
        return _v(value)
    return f"{_v(value)} ({interval[0]:.2f}–{interval[1]:.2f})"


def _cells(r: Mapping[str, Any], interval: Mapping[str, Any] | None) -> str:
    cells = [_cell(r.get(k), None if interval is None else interval.get(k)) for k in _METRICS]
    return " | ".join(cells)


def _deltas(a: Mapping[str, Any], b: Mapping[str, Any]) -> str:
    parts = []
    for k in _METRICS:
        x, y = a.get(k), b.get(k)
        parts.append(f"{k.replace('_', ' ')} {'—' if x is None or y is None else f'{x - y:+.3f}'}")
    return ", ".join(parts)


def _paper_row(p: Mapping[str, Any]) -> dict[str, Any]:
    return {k: p[k] for k in _METRICS}


def _systems(report: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    rows: list[tuple[str, Mapping[str, Any]]] = []
    for name, t in report["teachers"].items():
        if name != "exact":
            rows.append((row_name("teacher", name), t["test"]))
    for name, s in report["students"].items():
        rows.append((row_name("student", name), s["test"]))
    return rows


def render_markdown(report: Mapping[str, Any]) -> str:
    """The whole report (see :func:`perception.teacher.distill.run_distillation`)."""
    c = report["config"]
    frames = report["frames"]
    first = next(iter(report["teachers"].values()))["test"]
    n_true = first["n_true"]
    scenes = first.get("interval", {}).get("scenes")
    lines = [
        "# Distillation report (simulated teacher)",
        "",
        f"Truth: `{c['data']}` — {frames['train']} training frames used, {frames['val']} "
        f"validation, {frames['test']} test frames"
        + (f" from {scenes} held-out scenes" if scenes else "")
        + f" with {n_true} true masks. Negatives: {report['truth_source']}.",
        f"Students: `{c['arch']}`, {c['epochs']} epochs, batch {c['batch']}, seed {c['seed']}, "
        f"{c['threads'] or 'default'} torch thread(s) on {c['device']}, trained on pseudo-labels "
        "only (checkpoint and threshold chosen on pseudo-labelled validation frames).",
    ]
    if c.get("command"):
        lines += ["", "```sh", str(c["command"]), "```"]
    if c.get("bootstrap_resamples"):
        lines += [
            "",
            "In brackets: 90 % scene-bootstrap interval "
            f"({c['bootstrap_resamples']} resamples of the test scenes).",
        ]
    lines += ["", "## Model level (test split, IoU ≥ 0.5)", "", f"| System {_HEAD}", f"|---{_RULE}"]
    for label, r in _systems(report):
        lines.append(f"| {label} | {_cells(r, r.get('interval'))} |")
    paper = report["paper"]
    for key, label in (
        ("no-review", "paper: VLM (no review)"),
        ("self-review", "paper: VLM (self-review)"),
        ("distilled", "paper: Co-GLANCE (distilled)"),
    ):
        lines.append(f"| {label} | {_cells(_paper_row(paper[key]), None)} |")

    lines += ["", "## Per class (test split)", "", f"| Class | System {_HEAD}", f"|---|---{_RULE}"]
    for cls in CLASS_NAMES:
        for label, r in _systems(report):
            iv = r.get("interval", {}).get("per_class", {}).get(cls)
            pc = r["per_class"][cls]
            lines.append(f"| {cls} (n={pc['n_true']}) | {label} | {_cells(pc, iv)} |")
        for key, label in (
            ("no-review", "paper: VLM (no review)"),
            ("self-review", "paper: VLM (self-review)"),
            ("distilled", "paper: distilled"),
        ):
            pp = paper[key]["per_class"][cls]
            lines.append(f"| {cls} | {label} | {_cells(pp, None)} |")

    lines += [
        "",
        "## Teachers on the training frames used",
        "",
        f"| Teacher {_HEAD} frames |",
        f"|---{_RULE}---:|",
    ]
    for name, t in report["teachers"].items():
        r = t["train"]
        lines.append(f"| {row_name('teacher', name)} | {_cells(r, None)} | {r['images']} |")
    lines += ["", "What the noise model did (true occlusions; pseudo-labels by origin):", ""]
    for name, t in report["teachers"].items():
        sim = t["teach_report"]["simulated"]
        fates = ", ".join(f"{k} {v}" for k, v in sim["fates"].items())
        origins = ", ".join(f"{k} {v}" for k, v in sim["origins"].items())
        lines.append(f"* {name}: {fates}; pseudo-labels: {origins}")

    lines += [
        "",
        "## Students",
        "",
        "| Student | best epoch | pseudo-val joint F1 | threshold | train s | val s | ms/frame¹ |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in report["students"].items():
        tr = s["training"]
        pv = tr["pseudo_val"]
        lines.append(
            f"| {row_name('student', name)} | {tr['best_epoch']}/{tr['epochs']} | "
            f"{_v(pv['joint_f1'])} | {_v(pv['conf'])} | {tr['train_time_s']:.0f} | "
            f"{tr['val_time_s']:.0f} | {_v(s['inference']['median_ms'])} |"
        )
    lines += [
        "",
        "¹ median PyTorch inference per test frame (checkpoint, the training thread count),"
        " on whatever else the machine was running.",
    ]
    lines += ["", "## Differences (test split)", ""]
    students = report["students"]
    for name, s in students.items():
        if name == "exact":
            continue
        if name in report["teachers"]:
            lines.append(
                f"* {row_name('student', name)} minus its teacher: "
                + _deltas(s["test"], report["teachers"][name]["test"])
            )
        if "exact" in students:
            lines.append(
                f"* {row_name('student', name)} minus {row_name('student', 'exact')}: "
                + _deltas(s["test"], students["exact"]["test"])
            )

    cost = report["labelling_cost"]
    lines += [
        "",
        "## Labelling cost",
        "",
        f"{cost['frames_labelled']} frames were labelled per teacher. The simulated teacher "
        "makes no VLM calls (its `teach_report.json` has `null` tokens). The paper's pipeline "
        f"costs about {cost['paper_tokens_per_frame']:,} tokens and "
        f"{cost['paper_seconds_per_frame']} s per frame, i.e. "
        f"{cost['paper_pipeline_tokens_for_these_frames']:,} tokens and "
        f"{cost['paper_pipeline_hours_for_these_frames']} h for these frames (arithmetic from "
        "the paper's figures, not measured here).",
    ]
    return "\n".join(lines) + "\n"
