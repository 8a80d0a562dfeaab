"""Errors of the teacher pipeline, children of the project's error tree.

::

    PerceptionError                     (coglance.errors)
    └── TeacherError                    the teacher could not label a frame or a run
        ├── AnswerFormatError           a VLM answer breaks the output contract
        ├── VlmRequestError             the chat-completions endpoint failed
        │   ├── VlmTimeout              no answer within the time allowed, after retries
        │   └── VlmRejected             the endpoint refused the request (4xx); not retried
        └── SegmenterUnavailable        open-vocabulary weights or library missing

:class:`AnswerFormatError` carries the :class:`AnswerProblem` class of the defect, the
variable and the line it is about, so the review loop can log it, put it in the
provenance record and quote it back to the VLM in one corrective re-ask.
"""

from __future__ import annotations

import enum

from coglance.errors import PerceptionError

__all__ = [
    "AnswerFormatError",
    "AnswerProblem",
    "SegmenterUnavailable",
    "TeacherError",
    "VlmRejected",
    "VlmRequestError",
    "VlmTimeout",
]


class TeacherError(PerceptionError):
    """The teacher pipeline could not label a frame (or could not start)."""


class AnswerProblem(enum.Enum):
    """The classes of malformed answers the parser tells apart."""

    EMPTY = "empty"
    STRAY_TEXT = "stray text"
    BAD_QUOTING = "bad quoting"
    BAD_VALUE = "bad value"
    MISSING_VARIABLE = "missing variable"
    UNKNOWN_VARIABLE = "unknown variable"
    DUPLICATE_VARIABLE = "duplicate variable"
    LENGTH_MISMATCH = "length mismatch"
    UNKNOWN_LABEL = "unknown label"
    UNKNOWN_MASK = "unknown mask"
    ORDER = "order"
    BAD_KEYWORD = "bad keyword"
    INCONSISTENT = "inconsistent"


class AnswerFormatError(TeacherError):
    """A VLM answer does not follow the output contract.

    Parameters
    ----------
    message
        What is wrong and what would be valid (quoted back to the VLM verbatim).
    problem
        The class of defect.
    variable
        The contract variable it is about (``"KEEP"``), if any.
    line
        1-based line number in the answer, if known.
    """

    def __init__(
        self,
        message: str,
        *,
        problem: AnswerProblem,
        variable: str | None = None,
        line: int | None = None,
    ) -> None:
        self.problem = problem
        self.variable = variable
        self.line = line
        self.detail = message
        where = []
        if line is not None:
            where.append(f"line {line}")
        if variable is not None:
            where.append(variable)
        prefix = f"{', '.join(where)}: " if where else ""
        super().__init__(f"{problem.value}: {prefix}{message}")


class VlmRequestError(TeacherError):
    """The chat-completions endpoint failed (after the retries allowed).

    ``status`` is the HTTP status if there was one; ``attempts`` how many were made.
    """

    def __init__(self, message: str, *, status: int | None = None, attempts: int = 1) -> None:
        self.status = status
        self.attempts = attempts
        super().__init__(message)


class VlmTimeout(VlmRequestError):
    """No answer within the per-request timeout, on every attempt."""


class VlmRejected(VlmRequestError):
    """The endpoint refused the request with a client error (bad key, model, payload).

    Not retried: the same request would be refused again. 401/403/404 end a whole
    labelling run (every frame would fail the same way).
    """

    @property
    def fatal(self) -> bool:
        return self.status in (401, 403, 404)


class SegmenterUnavailable(TeacherError):
    """The open-vocabulary detector/segmenter cannot be loaded (weights or library)."""
