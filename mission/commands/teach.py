"""``coglance teach``: pseudo-label frames with a VLM teacher into a training dataset."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
from pathlib import Path
from typing import Any

from coglance.errors import CoGlanceError
from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["ENV_SEGMENTER_WEIGHTS", "register"]

log = logging.getLogger("coglance.teach")

ENV_SEGMENTER_WEIGHTS = "COGLANCE_SEGMENTER_WEIGHTS"
BUILTIN_SEGMENTER = "grounded-sam2"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "teach",
        help="pseudo-label frames with a vision-language model (YOLO-seg + COCO dataset)",
        description=(
            "Label the images in FRAMES with a vision-language model over an OpenAI-compatible "
            "chat-completions API: the VLM names occluders as detector keywords, Grounding DINO "
            "+ SAM 2 turn them into masks, and (with --review, the default) the VLM reviews "
            "its lettered masks over several turns and assigns each kept one a platform label "
            "(ground, either, both). Writes DATASET/ in the Ultralytics YOLO segmentation "
            "layout with data.yaml, COCO instance JSON per split, a provenance JSON per frame "
            "and teach_report.json. Re-running resumes: frames already labelled the same way "
            "are not sent again. The API key is read from the environment variable named by "
            "--api-key-env, never from the command line. Exit status 1 if some frames could "
            "not be labelled (they are listed; rerun to retry them)."
        ),
    )
    p.add_argument("--frames", type=Path, required=True, metavar="DIR", help="images to label")
    p.add_argument("--out", type=Path, required=True, metavar="DATASET", help="dataset to write")
    p.add_argument(
        "--review",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="contextual self-review (default) or the single-pass baseline (--no-review)",
    )
    p.add_argument(
        "--mission",
        type=Path,
        metavar="MISSION_DIR",
        help="take the drone altitude, camera pitch and ground camera height for the prompts "
        "from this mission (first aerial and first ground robot); default: 10 m, 45°, 0.5 m",
    )
    ctx = p.add_argument_group("platform context overrides")
    ctx.add_argument("--drone-alt", type=float, metavar="M", help="drone altitude, m")
    ctx.add_argument(
        "--camera-pitch-down", type=float, metavar="DEG", help="camera tilt below horizon, deg"
    )
    ctx.add_argument(
        "--ground-camera-height", type=float, metavar="M", help="ground robot camera height, m"
    )

    vlm = p.add_argument_group("VLM")
    vlm.add_argument(
        "--endpoint", metavar="URL", help="API base URL (default $COGLANCE_VLM_ENDPOINT)"
    )
    vlm.add_argument("--model", metavar="NAME", help="model name (default $COGLANCE_VLM_MODEL)")
    vlm.add_argument(
        "--api-key-env",
        default="COGLANCE_VLM_API_KEY",
        metavar="VAR",
        help="environment variable holding the API key (default COGLANCE_VLM_API_KEY)",
    )
    vlm.add_argument("--timeout", type=float, default=120.0, metavar="S", help="per request")
    vlm.add_argument("--retries", type=int, default=3, metavar="N", help="retries per request")
    vlm.add_argument(
        "--retry-backoff", type=float, default=1.0, metavar="S", help="first backoff, doubled"
    )
    vlm.add_argument("--temperature", type=float, metavar="T", help="sent only when given")
    vlm.add_argument("--max-completion-tokens", type=int, metavar="N", help="sent only when given")
    vlm.add_argument(
        "--image-max-side", type=int, metavar="PX", help="downsize images sent to the VLM"
    )
    vlm.add_argument("--image-detail", choices=["low", "high", "auto"], help="OpenAI detail hint")
    vlm.add_argument("--max-turns", type=int, default=3, metavar="N", help="review turns per frame")
    vlm.add_argument("--prompts", type=Path, metavar="DIR", help="your own prompt templates")
    vlm.add_argument("--prompt-version", default="v1", metavar="V", help="prompt file version")

    seg = p.add_argument_group("segmenter")
    seg.add_argument(
        "--segmenter",
        default=BUILTIN_SEGMENTER,
        metavar="NAME|MODULE:CALLABLE",
        help=f"{BUILTIN_SEGMENTER!r} (Grounding DINO + SAM 2 via transformers) or a factory "
        "called as CALLABLE(weights_dir=..., device=...) returning an OpenVocabSegmenter",
    )
    seg.add_argument(
        "--segmenter-weights",
        type=Path,
        metavar="DIR",
        help=f"local checkpoints (default ${ENV_SEGMENTER_WEIGHTS}); never downloaded",
    )
    seg.add_argument("--device", default="auto", help="torch device for the segmenter")
    seg.add_argument("--box-threshold", type=float, default=0.35, metavar="P")
    seg.add_argument("--text-threshold", type=float, default=0.25, metavar="P")

    data = p.add_argument_group("dataset")
    data.add_argument("--val-fraction", type=float, default=0.1, metavar="F")
    data.add_argument("--test-fraction", type=float, default=0.0, metavar="F")
    data.add_argument("--seed", type=int, default=0, help="seed of the split assignment")
    data.add_argument(
        "--resume",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="reuse frames already labelled in DATASET the same way (default)",
    )
    data.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    add_json_flag(p)
    p.set_defaults(func=run)


def _context(args: argparse.Namespace) -> Any:
    from coglance.perception.teacher.prompts import PlatformContext

    values: dict[str, float] = {}
    if args.mission is not None:
        from coglance.mission.spec import load_mission

        spec = load_mission(args.mission)
        if spec.aerial:
            a = spec.aerial[0]
            if a.camera_pitch_deg >= 0:
                raise CoGlanceError(
                    f"mission {spec.name!r}: robot {a.robot_id!r} has camera_pitch_deg = "
                    f"{a.camera_pitch_deg:g}; the teacher's prompts need a downward camera (< 0)"
                )
            values.update(drone_alt_m=a.survey_alt_m, camera_pitch_down_deg=-a.camera_pitch_deg)
            if len(spec.aerial) > 1:
                log.info("platform context from the first aerial robot, %r", a.robot_id)
        if spec.ground:
            values["ground_camera_height_m"] = spec.ground[0].camera_height_m
    for key, arg in (
        ("drone_alt_m", args.drone_alt),
        ("camera_pitch_down_deg", args.camera_pitch_down),
        ("ground_camera_height_m", args.ground_camera_height),
    ):
        if arg is not None:
            values[key] = arg
    try:
        return PlatformContext(**values)
    except ValueError as exc:
        raise CoGlanceError(f"platform context: {exc}") from exc


def _segmenter(args: argparse.Namespace) -> Any:
    from coglance.perception.teacher.errors import TeacherError
    from coglance.perception.teacher.segmenter import OpenVocabSegmenter

    weights = args.segmenter_weights
    if weights is None and os.environ.get(ENV_SEGMENTER_WEIGHTS):
        weights = Path(os.environ[ENV_SEGMENTER_WEIGHTS])
    if args.segmenter == BUILTIN_SEGMENTER:
        if weights is None:
            raise TeacherError(
                f"no segmenter weights: pass --segmenter-weights DIR or set "
                f"${ENV_SEGMENTER_WEIGHTS} (a directory with a Grounding DINO and a SAM 2 "
                "transformers checkpoint)"
            )
        from coglance.perception.teacher.grounded_sam2 import GroundedSam2Segmenter

        return GroundedSam2Segmenter(
            weights,
            device=args.device,
            box_threshold=args.box_threshold,
            text_threshold=args.text_threshold,
        )
    module_name, sep, attr = args.segmenter.partition(":")
    if not sep or not module_name or not attr:
        raise TeacherError(
            f"--segmenter {args.segmenter!r}: give {BUILTIN_SEGMENTER!r} or MODULE:CALLABLE"
        )
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise TeacherError(f"--segmenter {args.segmenter!r} cannot be imported: {exc}") from exc
    seg = factory(weights_dir=weights, device=args.device)
    if not isinstance(seg, OpenVocabSegmenter):
        raise TeacherError(
            f"--segmenter {args.segmenter!r} returned {type(seg).__name__}, which lacks "
            "name and segment(image_bgr, keywords)"
        )
    return seg


def _text(report: dict[str, Any], args: argparse.Namespace, model: str) -> str:
    c = report["cost"]
    mode = "self-review" if args.review else "single pass"

    def fmt(v: float | None, spec: str) -> str:
        return "n/a" if v is None else format(v, spec)

    lines = [
        f"teach: {report['frames']} frames → {args.out} ({mode}, model {model})",
        f"  labelled {report['labelled']}, reused {report['reused']}, failed {report['failed']}",
        "  instances "
        + ", ".join(f"{k} {v}" for k, v in report["instances"].items())
        + f"; dataset {args.out / 'data.yaml'}",
        f"  cost      {c['frames_sent']} frames sent, {c['vlm_calls']} VLM calls "
        f"({c['corrective_asks']} corrective), {c['total_tokens']:,} tokens "
        f"({fmt(c['tokens_per_frame'], ',.0f')}/frame), {fmt(c['seconds_per_frame'], '.2f')} "
        f"s/frame (VLM {fmt(c['vlm_seconds_per_frame'], '.2f')}, segmenter "
        f"{fmt(c['segmenter_seconds_per_frame'], '.2f')}), "
        f"{fmt(c['review_turns_per_frame'], '.2f')} review turns/frame",
    ]
    if c["frames_without_token_counts"]:
        lines.append(
            f"  note      {c['frames_without_token_counts']} frame(s) without token counts "
            "from the server"
        )
    for f in report["failures"]:
        lines.append(f"  failed    {f['frame']}: {f['error']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import sys

    from coglance.perception.teacher.errors import TeacherError
    from coglance.perception.teacher.loop import LoopSettings
    from coglance.perception.teacher.prompts import PromptSet
    from coglance.perception.teacher.run import discover_frames, teach
    from coglance.perception.teacher.vlm import ChatClient, VlmConfig

    # Everything that can be wrong with the request is checked before DATASET is touched.
    context = _context(args)
    frames = discover_frames(
        args.frames,
        val_fraction=args.val_fraction,
        test_fraction=args.test_fraction,
        seed=args.seed,
    )
    prompts = PromptSet.load(args.prompts, args.prompt_version)
    try:
        settings = LoopSettings(
            review=args.review,
            max_review_turns=args.max_turns,
            image_max_side_px=args.image_max_side,
            image_detail=args.image_detail,
        )
    except ValueError as exc:
        raise TeacherError(str(exc)) from exc
    config = VlmConfig.from_env(
        endpoint=args.endpoint,
        model=args.model,
        api_key_env=args.api_key_env,
        timeout_s=args.timeout,
        max_retries=args.retries,
        backoff_initial_s=args.retry_backoff,
        backoff_max_s=max(30.0, args.retry_backoff),
        temperature=args.temperature,
        max_completion_tokens=args.max_completion_tokens,
    )
    segmenter = _segmenter(args)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    with ChatClient(config) as client:
        report = teach(
            frames,
            args.out,
            client=client,
            segmenter=segmenter,
            prompts=prompts,
            context=context,
            settings=settings,
            run_info={"endpoint": config.endpoint, "model": config.model},
            resume=args.resume,
            progress=progress,
        )
    data = report.as_dict()
    emit(args, data, _text(data, args, config.model))
    return 1 if report.failed else 0
