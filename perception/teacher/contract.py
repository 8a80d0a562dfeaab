"""The VLM's output contract: a strict parser and its inverse, the canonical formatter.

The prompts ask the VLM to answer with nothing but a few Python-looking assignments::

    TEXT_PROMPT = "tree canopy . concrete wall ."
    EXPLANATIONS = np.array(["hides the ground beneath", "hides the space behind it"])

Nothing here evaluates that text. A small lexer and a grammar accept exactly::

    answer     := NEWLINE* [ assignment ( NEWLINE+ assignment )* ] NEWLINE*
    assignment := NAME "=" value
    value      := STRING | "np" "." "array" "(" "[" [ STRING ( "," STRING )* [","] ] "]" ")"
    STRING     := '"' … '"' | "'" … "'"      escapes: \\ \" \' \n \r \t

with newlines free inside brackets. The whole answer may be wrapped in one Markdown
code fence (```` ``` ```` or ```` ```python ````), which is unambiguous formatting and
is removed first. Anything else — prose before or after, comments, bare words, numbers,
string prefixes, triple or typographic quotes, a bare ``[...]`` list, a variable given
twice, missing or unknown — raises :class:`~perception.teacher.errors.AnswerFormatError`
with the :class:`~perception.teacher.errors.AnswerProblem` class, the variable and the
line. Variables may come in any order.

On top of the syntax each answer kind checks its meaning: keyword lists (``"a . b ."``,
words of letters/digits/``-'/&``), equal lengths where the contract pairs entries,
platform labels (``ground``/``either``/``both``, case-insensitive), mask letters that
exist and come in alphabetical order, and that ``REVIEW``'s verdicts agree with
``KEEP`` and with the number of ``UPDATED_KEYWORDS``. A parsed answer is therefore
never silently wrong about which mask gets which label.

The ``format_*`` functions write the canonical form that ``parse_*`` reads back
unchanged (property-tested with hypothesis).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.teacher.errors import AnswerFormatError, AnswerProblem

__all__ = [
    "MAX_MASKS",
    "KeywordAnswer",
    "ReviewAnswer",
    "SinglePassAnswer",
    "Verdict",
    "format_keyword_answer",
    "format_review_answer",
    "format_single_pass_answer",
    "keywords_to_text_prompt",
    "mask_letters",
    "normalise_keyword",
    "parse_keyword_answer",
    "parse_review_answer",
    "parse_single_pass_answer",
]

#: Masks are lettered a..z in an overlay; more than this are never shown at once.
MAX_MASKS = 26

Verdict = Literal["keep", "remove bad", "remove wrong"]
_VERDICT_RE = re.compile(r"\s*(keep|remove[ \t]+bad|remove[ \t]+wrong)(?![A-Za-z])", re.IGNORECASE)
_KEYWORD_EXTRA_CHARS = frozenset(" -'/&")
_LABEL_NAMES = ", ".join(p.value for p in PLATFORM_LABELS)


def mask_letters(n: int) -> tuple[str, ...]:
    """The letters naming ``n`` masks in an overlay: ``("a", "b", …)``."""
    if not 0 <= n <= MAX_MASKS:
        raise ValueError(f"between 0 and {MAX_MASKS} masks can be lettered, not {n}")
    return tuple(chr(ord("a") + i) for i in range(n))


# ---------------------------------------------------------------------------------
# answer objects


@dataclass(frozen=True, kw_only=True)
class KeywordAnswer:
    """Answer to the initial keyword prompt: occluder keywords and why each hides space."""

    keywords: tuple[str, ...]
    explanations: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.keywords) != len(self.explanations):
            raise ValueError("keywords and explanations must have the same length")


@dataclass(frozen=True, kw_only=True)
class SinglePassAnswer:
    """Answer to the single-pass (no review) prompt: keywords with their platform labels."""

    keywords: tuple[str, ...]
    explanations: tuple[str, ...]
    platforms: tuple[PlatformLabel, ...]

    def __post_init__(self) -> None:
        if not len(self.keywords) == len(self.explanations) == len(self.platforms):
            raise ValueError("keywords, explanations and platforms must have the same length")


@dataclass(frozen=True, kw_only=True)
class ReviewAnswer:
    """Answer to a self-review turn over ``len(reviews)`` lettered masks.

    ``keep[i]`` (a mask letter) gets ``platforms[i]``; ``updated_keywords`` regenerate
    masks dropped as badly aligned; ``new_keywords`` name occluders missed entirely.
    """

    reviews: tuple[str, ...]
    keep: tuple[str, ...]
    platforms: tuple[PlatformLabel, ...]
    updated_keywords: tuple[str, ...]
    new_keywords: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.keep) != len(self.platforms):
            raise ValueError("keep and platforms must have the same length")

    @property
    def kept(self) -> dict[str, PlatformLabel]:
        """Mask letter → platform label, for the kept masks."""
        return dict(zip(self.keep, self.platforms, strict=True))

    @property
    def verdicts(self) -> tuple[Verdict | None, ...]:
        """The verdict each ``REVIEW`` entry starts with, one per mask in letter order.

        Never ``None`` in a parsed answer (the parser requires a verdict).
        """
        return tuple(_verdict(r) for r in self.reviews)


# ---------------------------------------------------------------------------------
# lexer


@dataclass(frozen=True)
class _Tok:
    kind: str  # WORD, STRING, PUNCT, NEWLINE, EOF
    value: str
    line: int
    col: int


_QUOTE_LIKE = frozenset("`“”„‟‘’‚‛«»")
_ESCAPES = {"\\": "\\", '"': '"', "'": "'", "n": "\n", "r": "\r", "t": "\t"}
_PUNCT = frozenset("=.()[],")
_STRING_PREFIXES = frozenset({"r", "u", "b", "f", "rb", "br", "fr", "rf"})


def _err(problem: AnswerProblem, message: str, *, line: int | None = None, var: str | None = None):
    return AnswerFormatError(message, problem=problem, variable=var, line=line)


def _strip_fence(text: str) -> str:
    """Remove one Markdown code fence wrapping the whole answer, if there is one."""
    lines = text.strip().split("\n")
    if (
        len(lines) >= 2
        and re.fullmatch(r"```[A-Za-z0-9_+-]*\s*", lines[0])
        and lines[-1].strip() == "```"
    ):
        return "\n".join(lines[1:-1])
    return text


def _line_text(text: str, line: int) -> str:
    lines = text.split("\n")
    s = lines[line - 1].strip() if 0 < line <= len(lines) else ""
    return s if len(s) <= 80 else s[:77] + "..."


def _lex(text: str) -> list[_Tok]:
    toks: list[_Tok] = []
    i, line, col0, depth, n = 0, 1, 0, 0, len(text)
    while i < n:
        c = text[i]
        col = i - col0 + 1
        if c == "\n":
            if depth == 0:
                toks.append(_Tok("NEWLINE", "\n", line, col))
            i += 1
            line += 1
            col0 = i
        elif c in " \t\r\ufeff":
            i += 1
        elif c in "\"'":
            value, i = _lex_string(text, i, line)
            if i < n and text[i] in "\"'":
                raise _err(
                    AnswerProblem.BAD_QUOTING,
                    "adjacent or triple-quoted strings are not allowed; write each entry as "
                    'one "..." string',
                    line=line,
                )
            toks.append(_Tok("STRING", value, line, col))
        elif c.isalnum() or c == "_":
            j = i
            while j < n and (text[j].isalnum() or text[j] == "_"):
                j += 1
            word = text[i:j]
            if j < n and text[j] in "\"'":
                # A quote never follows a word directly in the grammar: either a string
                # prefix (r"", f"") or prose such as "Here's".
                if word.lower() in _STRING_PREFIXES:
                    raise _err(
                        AnswerProblem.BAD_QUOTING,
                        f"string prefix {word!r} before a quote is not allowed; write plain "
                        '"..." strings',
                        line=line,
                    )
                raise _err(
                    AnswerProblem.STRAY_TEXT,
                    f"unexpected text {_line_text(text, line)!r}; answer with only the "
                    "assignments of the output format, no other text",
                    line=line,
                )
            toks.append(_Tok("WORD", word, line, col))
            i = j
        elif c in _PUNCT:
            if c in "([":
                depth += 1
            elif c in ")]":
                depth = max(0, depth - 1)
            toks.append(_Tok("PUNCT", c, line, col))
            i += 1
        elif c in _QUOTE_LIKE:
            raise _err(
                AnswerProblem.BAD_QUOTING,
                f'character {c!r} is not a valid quote; use ASCII double quotes "..." '
                f"(near {_line_text(text, line)!r})",
                line=line,
            )
        else:
            raise _err(
                AnswerProblem.STRAY_TEXT,
                f"unexpected {c!r} in {_line_text(text, line)!r}; answer with only the "
                "assignments of the output format, no other text",
                line=line,
            )
    toks.append(_Tok("EOF", "", line, n - col0 + 1))
    return toks


def _lex_string(text: str, i: int, line: int) -> tuple[str, int]:
    quote = text[i]
    out: list[str] = []
    j = i + 1
    n = len(text)
    while j < n:
        c = text[j]
        if c == quote:
            return "".join(out), j + 1
        if c == "\n":
            break
        if c == "\\":
            if j + 1 >= n:
                break
            e = text[j + 1]
            if e not in _ESCAPES:
                raise _err(
                    AnswerProblem.BAD_QUOTING,
                    f"unknown escape \\{e} in a string; only \\\\, \\\", \\', \\n, \\r and "
                    "\\t are allowed",
                    line=line,
                )
            out.append(_ESCAPES[e])
            j += 2
            continue
        out.append(c)
        j += 1
    raise _err(
        AnswerProblem.BAD_QUOTING,
        f"unterminated string starting {text[i : i + 30]!r}; close every string with "
        f"{quote} on the same line",
        line=line,
    )


# ---------------------------------------------------------------------------------
# grammar


Value = str | tuple[str, ...]


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.toks = _lex(text)
        self.pos = 0

    def peek(self) -> _Tok:
        return self.toks[self.pos]

    def take(self) -> _Tok:
        t = self.toks[self.pos]
        self.pos += 1
        return t

    def stray(self, t: _Tok, what: str) -> AnswerFormatError:
        return _err(
            AnswerProblem.STRAY_TEXT,
            f"expected {what}, found {t.value or 'end of answer'!r} in "
            f"{_line_text(self.text, t.line)!r}; answer with only the assignments of the "
            "output format, one per line, no other text",
            line=t.line,
        )

    def expect(self, kind: str, value: str, what: str, var: str | None) -> _Tok:
        t = self.take()
        if t.kind != kind or t.value != value:
            if t.kind == "EOF":
                raise _err(
                    AnswerProblem.BAD_VALUE,
                    f"answer ends before {what}; close np.array([...]) completely",
                    line=t.line,
                    var=var,
                )
            raise _err(
                AnswerProblem.BAD_VALUE,
                f"expected {what}, found {t.value!r} in {_line_text(self.text, t.line)!r}",
                line=t.line,
                var=var,
            )
        return t

    def parse(self) -> tuple[dict[str, Value], dict[str, int]]:
        values: dict[str, Value] = {}
        lines: dict[str, int] = {}
        self.skip_newlines()
        while self.peek().kind != "EOF":
            name = self.take()
            if name.kind != "WORD":
                raise self.stray(name, "a variable assignment NAME = ...")
            eq = self.peek()
            if eq.kind != "PUNCT" or eq.value != "=":
                raise self.stray(eq, f"'=' after {name.value!r}")
            self.take()
            value = self.value(name.value)
            if name.value in values:
                raise _err(
                    AnswerProblem.DUPLICATE_VARIABLE,
                    f"{name.value} is assigned twice (lines {lines[name.value]} and "
                    f"{name.line}); give each variable exactly once",
                    line=name.line,
                    var=name.value,
                )
            values[name.value] = value
            lines[name.value] = name.line
            end = self.peek()
            if end.kind not in ("NEWLINE", "EOF"):
                raise self.stray(end, f"a new line after the value of {name.value}")
            self.skip_newlines()
        return values, lines

    def skip_newlines(self) -> None:
        while self.peek().kind == "NEWLINE":
            self.take()

    def value(self, var: str) -> Value:
        t = self.take()
        if t.kind == "STRING":
            return t.value
        if t.kind == "WORD" and t.value == "np":
            self.expect("PUNCT", ".", "'.' in np.array", var)
            self.expect("WORD", "array", "'array' in np.array", var)
            self.expect("PUNCT", "(", "'(' after np.array", var)
            self.expect("PUNCT", "[", "'[' inside np.array(", var)
            items = self.items(var)
            self.expect("PUNCT", ")", "')' closing np.array(", var)
            return tuple(items)
        if t.kind == "PUNCT" and t.value == "[":
            raise _err(
                AnswerProblem.BAD_VALUE,
                'write lists as np.array(["...", "..."]), not as a bare [...]',
                line=t.line,
                var=var,
            )
        if t.kind in ("NEWLINE", "EOF"):
            raise _err(
                AnswerProblem.BAD_VALUE,
                'no value after "="; give a quoted string or np.array([...])',
                line=t.line,
                var=var,
            )
        if t.kind == "WORD" and self.peek().kind == "PUNCT" and self.peek().value in ".(":
            raise _err(
                AnswerProblem.BAD_VALUE,
                f"{t.value}{self.peek().value}... is not allowed; write lists exactly as "
                'np.array(["...", ...])',
                line=t.line,
                var=var,
            )
        if t.kind == "WORD":
            raise _err(
                AnswerProblem.BAD_QUOTING,
                f'bare word {t.value!r}; values must be "double-quoted" strings or '
                "np.array([...]) of them",
                line=t.line,
                var=var,
            )
        raise _err(
            AnswerProblem.BAD_VALUE,
            f"expected a quoted string or np.array([...]), found {t.value!r}",
            line=t.line,
            var=var,
        )

    def items(self, var: str) -> list[str]:
        items: list[str] = []
        while True:
            t = self.take()
            if t.kind == "PUNCT" and t.value == "]":
                return items
            if t.kind == "STRING":
                items.append(t.value)
                sep = self.take()
                if sep.kind == "PUNCT" and sep.value == "]":
                    return items
                if sep.kind == "PUNCT" and sep.value == ",":
                    continue
                if sep.kind == "STRING":
                    raise _err(
                        AnswerProblem.BAD_QUOTING,
                        "two strings without a comma between them; separate entries with ','",
                        line=sep.line,
                        var=var,
                    )
                raise _err(
                    AnswerProblem.BAD_VALUE,
                    f"expected ',' or ']' after an entry, found {sep.value or 'end of answer'!r}",
                    line=sep.line,
                    var=var,
                )
            if t.kind == "WORD":
                raise _err(
                    AnswerProblem.BAD_QUOTING,
                    f'array entry {t.value!r} is not quoted; every entry must be a "..." string',
                    line=t.line,
                    var=var,
                )
            if t.kind == "EOF":
                raise _err(
                    AnswerProblem.BAD_VALUE,
                    "answer ends inside np.array([...]); close the array",
                    line=t.line,
                    var=var,
                )
            raise _err(
                AnswerProblem.BAD_VALUE,
                f"expected a quoted entry or ']', found {t.value!r}",
                line=t.line,
                var=var,
            )


Kind = Literal["string", "array"]


def _assignments(text: str, schema: Mapping[str, Kind]) -> tuple[dict[str, Value], dict[str, int]]:
    """Parse ``text`` and check it assigns exactly the variables of ``schema``."""
    if not isinstance(text, str) or not text.strip():
        raise _err(AnswerProblem.EMPTY, "the answer is empty; give the assignments requested")
    body = _strip_fence(text)
    values, lines = _Parser(body).parse()
    expected = ", ".join(schema)
    for name in values:
        if name not in schema:
            raise _err(
                AnswerProblem.UNKNOWN_VARIABLE,
                f"{name} is not part of this answer; give exactly {expected}",
                line=lines[name],
                var=name,
            )
    for name, kind in schema.items():
        if name not in values:
            raise _err(
                AnswerProblem.MISSING_VARIABLE,
                f"{name} is missing; give exactly {expected}",
                var=name,
            )
        v = values[name]
        if kind == "string" and not isinstance(v, str):
            raise _err(
                AnswerProblem.BAD_VALUE,
                f'{name} must be one quoted string ("a . b ."), not np.array',
                line=lines[name],
                var=name,
            )
        if kind == "array" and isinstance(v, str):
            raise _err(
                AnswerProblem.BAD_VALUE,
                f'{name} must be np.array(["...", ...]), not a single string',
                line=lines[name],
                var=name,
            )
    return values, lines


# ---------------------------------------------------------------------------------
# meaning


def normalise_keyword(raw: str, *, variable: str, line: int | None = None) -> str:
    """Check one detector keyword and return it lower-cased with single spaces.

    Raises ``AnswerFormatError(BAD_KEYWORD)`` for an empty keyword or one with
    characters other than letters, digits, spaces and ``-'/&`` (commas, semicolons or
    dots mean several keywords were run together).
    """
    kw = " ".join(raw.split()).lower()
    if not kw:
        raise _err(AnswerProblem.BAD_KEYWORD, "empty keyword", line=line, var=variable)
    bad = sorted({c for c in kw if not (c.isalnum() or c in _KEYWORD_EXTRA_CHARS)})
    if bad:
        hint = "; separate keywords in TEXT_PROMPT with ' . '" if variable == "TEXT_PROMPT" else ""
        raise _err(
            AnswerProblem.BAD_KEYWORD,
            f"keyword {raw!r} contains {''.join(bad)!r}; a keyword is a short noun phrase of "
            f"letters and digits{hint}",
            line=line,
            var=variable,
        )
    return kw


def _text_prompt_keywords(text: str, line: int) -> tuple[str, ...]:
    if not text.strip():
        return ()
    parts = [p.strip() for p in text.split(".")]
    if parts and parts[-1] == "":
        parts.pop()  # the trailing " ." of Grounding DINO's format
    for p in parts:
        if not p:
            raise _err(
                AnswerProblem.BAD_KEYWORD,
                f'empty keyword between dots in {text!r}; write "keyword one . keyword two ."',
                line=line,
                var="TEXT_PROMPT",
            )
    return tuple(normalise_keyword(p, variable="TEXT_PROMPT", line=line) for p in parts)


def _keywords(values: Sequence[str], variable: str, line: int) -> tuple[str, ...]:
    return tuple(normalise_keyword(v, variable=variable, line=line) for v in values)


def _labels(values: Sequence[str], line: int) -> tuple[PlatformLabel, ...]:
    out = []
    for i, v in enumerate(values):
        try:
            out.append(PlatformLabel(v.strip().lower()))
        except ValueError:
            raise _err(
                AnswerProblem.UNKNOWN_LABEL,
                f"entry {i + 1} is {v!r}; each entry must be exactly one of: {_LABEL_NAMES}",
                line=line,
                var="REQUIRED_PLATFORM",
            ) from None
    return tuple(out)


def _same_length(a: str, na: int, b: str, nb: int, line: int) -> None:
    if na != nb:
        raise _err(
            AnswerProblem.LENGTH_MISMATCH,
            f"{b} has {nb} entries but {a} has {na}; they must pair up one to one, in the "
            "same order",
            line=line,
            var=b,
        )


def _verdict(review: str) -> Verdict | None:
    m = _VERDICT_RE.match(review)
    if m is None:
        return None
    word = " ".join(m.group(1).lower().split())
    return word  # type: ignore[return-value]


def parse_keyword_answer(text: str) -> KeywordAnswer:
    """Parse the answer to the initial keyword prompt (``TEXT_PROMPT``, ``EXPLANATIONS``)."""
    values, lines = _assignments(text, {"TEXT_PROMPT": "string", "EXPLANATIONS": "array"})
    kws = _text_prompt_keywords(str(values["TEXT_PROMPT"]), lines["TEXT_PROMPT"])
    expl = tuple(values["EXPLANATIONS"])
    _same_length("TEXT_PROMPT", len(kws), "EXPLANATIONS", len(expl), lines["EXPLANATIONS"])
    return KeywordAnswer(keywords=kws, explanations=expl)


def parse_single_pass_answer(text: str) -> SinglePassAnswer:
    """Parse the single-pass answer (``TEXT_PROMPT``, ``EXPLANATIONS``, ``REQUIRED_PLATFORM``)."""
    values, lines = _assignments(
        text,
        {"TEXT_PROMPT": "string", "EXPLANATIONS": "array", "REQUIRED_PLATFORM": "array"},
    )
    kws = _text_prompt_keywords(str(values["TEXT_PROMPT"]), lines["TEXT_PROMPT"])
    expl = tuple(values["EXPLANATIONS"])
    _same_length("TEXT_PROMPT", len(kws), "EXPLANATIONS", len(expl), lines["EXPLANATIONS"])
    raw_labels = tuple(values["REQUIRED_PLATFORM"])
    _same_length(
        "TEXT_PROMPT", len(kws), "REQUIRED_PLATFORM", len(raw_labels), lines["REQUIRED_PLATFORM"]
    )
    labels = _labels(raw_labels, lines["REQUIRED_PLATFORM"])
    return SinglePassAnswer(keywords=kws, explanations=expl, platforms=labels)


_REVIEW_SCHEMA: dict[str, Kind] = {
    "REVIEW": "array",
    "KEEP": "array",
    "REQUIRED_PLATFORM": "array",
    "UPDATED_KEYWORDS": "array",
    "NEW_KEYWORDS": "array",
}


def parse_review_answer(text: str, *, n_masks: int) -> ReviewAnswer:
    """Parse a self-review answer about ``n_masks`` masks lettered ``a, b, …``."""
    letters = mask_letters(n_masks)
    values, lines = _assignments(text, _REVIEW_SCHEMA)
    reviews = tuple(values["REVIEW"])
    if len(reviews) != n_masks:
        raise _err(
            AnswerProblem.LENGTH_MISMATCH,
            f"REVIEW has {len(reviews)} entries but there are {n_masks} masks "
            f"({', '.join(letters) or 'none'}); give one verdict per mask in letter order",
            line=lines["REVIEW"],
            var="REVIEW",
        )
    verdicts: list[Verdict] = []
    for letter, r in zip(letters, reviews, strict=True):
        v = _verdict(r)
        if v is None:
            raise _err(
                AnswerProblem.BAD_VALUE,
                f"the REVIEW entry for mask {letter} ({r[:40]!r}) must start with 'keep', "
                "'remove bad' or 'remove wrong'",
                line=lines["REVIEW"],
                var="REVIEW",
            )
        verdicts.append(v)

    keep: list[str] = []
    for raw in values["KEEP"]:
        k = raw.strip().lower()
        if k not in letters:
            raise _err(
                AnswerProblem.UNKNOWN_MASK,
                f"{raw!r} is not a mask letter; the masks are {', '.join(letters) or 'none'}",
                line=lines["KEEP"],
                var="KEEP",
            )
        if keep and k <= keep[-1]:
            raise _err(
                AnswerProblem.ORDER,
                f"KEEP lists {raw!r} after {keep[-1]!r}; list each kept mask once, in "
                "alphabetical order",
                line=lines["KEEP"],
                var="KEEP",
            )
        keep.append(k)
    said_keep = [ltr for ltr, v in zip(letters, verdicts, strict=True) if v == "keep"]
    if said_keep != keep:
        raise _err(
            AnswerProblem.INCONSISTENT,
            f"REVIEW keeps masks [{', '.join(said_keep)}] but KEEP lists [{', '.join(keep)}]; "
            "KEEP must list exactly the masks whose verdict is 'keep'",
            line=lines["KEEP"],
            var="KEEP",
        )
    raw_labels = tuple(values["REQUIRED_PLATFORM"])
    _same_length(
        "KEEP", len(keep), "REQUIRED_PLATFORM", len(raw_labels), lines["REQUIRED_PLATFORM"]
    )
    labels = _labels(raw_labels, lines["REQUIRED_PLATFORM"])
    updated = _keywords(values["UPDATED_KEYWORDS"], "UPDATED_KEYWORDS", lines["UPDATED_KEYWORDS"])
    n_bad = sum(v == "remove bad" for v in verdicts)
    if len(updated) > n_bad:
        raise _err(
            AnswerProblem.INCONSISTENT,
            f"UPDATED_KEYWORDS has {len(updated)} entries but only {n_bad} masks are "
            "'remove bad'; give corrected keywords only for masks removed as badly aligned "
            "(new occluders go in NEW_KEYWORDS)",
            line=lines["UPDATED_KEYWORDS"],
            var="UPDATED_KEYWORDS",
        )
    new = _keywords(values["NEW_KEYWORDS"], "NEW_KEYWORDS", lines["NEW_KEYWORDS"])
    return ReviewAnswer(
        reviews=reviews,
        keep=tuple(keep),
        platforms=labels,
        updated_keywords=updated,
        new_keywords=new,
    )


# ---------------------------------------------------------------------------------
# canonical formatting


def _quote(s: str) -> str:
    body = (
        s.replace("\\", "\\\\")
        .replace('"', '\\"')
        .replace("\n", "\\n")
        .replace("\r", "\\r")
        .replace("\t", "\\t")
    )
    return f'"{body}"'


def _array(items: Sequence[str]) -> str:
    return "np.array([" + ", ".join(_quote(s) for s in items) + "])"


def keywords_to_text_prompt(keywords: Sequence[str]) -> str:
    """Grounding DINO's text prompt: ``"tree canopy . concrete wall ."`` (``""`` if none)."""
    return " ".join(f"{k} ." for k in keywords)


def format_keyword_answer(a: KeywordAnswer) -> str:
    """The canonical text of a keyword answer (what :func:`parse_keyword_answer` reads)."""
    return (
        f"TEXT_PROMPT = {_quote(keywords_to_text_prompt(a.keywords))}\n"
        f"EXPLANATIONS = {_array(a.explanations)}\n"
    )


def format_single_pass_answer(a: SinglePassAnswer) -> str:
    """The canonical text of a single-pass answer."""
    return (
        f"TEXT_PROMPT = {_quote(keywords_to_text_prompt(a.keywords))}\n"
        f"EXPLANATIONS = {_array(a.explanations)}\n"
        f"REQUIRED_PLATFORM = {_array([p.value for p in a.platforms])}\n"
    )


def format_review_answer(a: ReviewAnswer) -> str:
    """The canonical text of a review answer."""
    return (
        f"REVIEW = {_array(a.reviews)}\n"
        f"KEEP = {_array(a.keep)}\n"
        f"REQUIRED_PLATFORM = {_array([p.value for p in a.platforms])}\n"
        f"UPDATED_KEYWORDS = {_array(a.updated_keywords)}\n"
        f"NEW_KEYWORDS = {_array(a.new_keywords)}\n"
    )
