"""The VLM answer parser: every allowed form, every malformed class, and fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.teacher.contract import (
    KeywordAnswer,
    ReviewAnswer,
    SinglePassAnswer,
    format_keyword_answer,
    format_review_answer,
    format_single_pass_answer,
    parse_keyword_answer,
    parse_review_answer,
    parse_single_pass_answer,
)
from coglance.perception.teacher.errors import AnswerFormatError, AnswerProblem

PAPER_STYLE_REVIEW = """REVIEW = np.array(["keep - dense canopy hides the ground beneath.", \
"remove bad - mask boundary is misaligned with the wall.", \
"remove wrong - a shadow with nothing behind it."])
KEEP = np.array(["a"])
REQUIRED_PLATFORM = np.array(["ground"])
UPDATED_KEYWORDS = np.array(["concrete wall"])
NEW_KEYWORDS = np.array(["tall grass"])
"""


def problem(fn, text: str, **kw) -> AnswerProblem:
    with pytest.raises(AnswerFormatError) as info:
        fn(text, **kw)
    assert str(info.value)  # always a message
    return info.value.problem


# --- accepted forms ---------------------------------------------------------------


def test_paper_style_review_answer_is_read_exactly() -> None:
    a = parse_review_answer(PAPER_STYLE_REVIEW, n_masks=3)
    assert a.keep == ("a",)
    assert a.kept == {"a": PlatformLabel.GROUND}
    assert a.updated_keywords == ("concrete wall",)
    assert a.new_keywords == ("tall grass",)
    assert a.verdicts == ("keep", "remove bad", "remove wrong")


def test_keyword_answer_with_grounding_dino_text_prompt() -> None:
    a = parse_keyword_answer(
        'TEXT_PROMPT = "tree canopy . Dense  Bushes ."\n'
        'EXPLANATIONS = np.array([\'hides the ground\', "hides the \\"inside\\""])'
    )
    assert a.keywords == ("tree canopy", "dense bushes")
    assert a.explanations == ("hides the ground", 'hides the "inside"')


def test_empty_answers_mean_no_occlusion() -> None:
    assert parse_keyword_answer('TEXT_PROMPT = ""\nEXPLANATIONS = np.array([])').keywords == ()
    a = parse_single_pass_answer(
        'TEXT_PROMPT = ""\nEXPLANATIONS = np.array([])\nREQUIRED_PLATFORM = np.array([])'
    )
    assert a.keywords == () and a.platforms == ()


def test_fence_multiline_arrays_trailing_comma_any_order_and_label_case() -> None:
    text = """```python
REQUIRED_PLATFORM = np.array([
    "Either",
    " both ",
])
TEXT_PROMPT = "cargo trailer . ditch bank"
EXPLANATIONS = np.array(["space behind it", "bottom out of view",])
```"""
    a = parse_single_pass_answer(text)
    assert a.keywords == ("cargo trailer", "ditch bank")
    assert a.platforms == (PlatformLabel.EITHER, PlatformLabel.BOTH)


def test_review_with_no_masks() -> None:
    a = parse_review_answer(
        "REVIEW = np.array([])\nKEEP = np.array([])\nREQUIRED_PLATFORM = np.array([])\n"
        'UPDATED_KEYWORDS = np.array([])\nNEW_KEYWORDS = np.array(["stone wall"])',
        n_masks=0,
    )
    assert a.keep == () and a.new_keywords == ("stone wall",)


# --- every malformed class --------------------------------------------------------

R = PAPER_STYLE_REVIEW


@pytest.mark.parametrize(
    ("text", "expected", "variable"),
    [
        ("", AnswerProblem.EMPTY, None),
        ("   \n  ", AnswerProblem.EMPTY, None),
        ("Here is my review:\n" + R, AnswerProblem.STRAY_TEXT, None),
        ("Sure! " + R, AnswerProblem.STRAY_TEXT, None),
        (R + "\nI hope this helps.", AnswerProblem.STRAY_TEXT, None),
        (R.replace("])\nKEEP", "]) # verdicts\nKEEP"), AnswerProblem.STRAY_TEXT, None),
        (
            R.replace('KEEP = np.array(["a"])', 'KEEP = np.array(["a"]) KEEP2'),
            AnswerProblem.STRAY_TEXT,
            None,
        ),
        (R.replace('["a"]', "[a]"), AnswerProblem.BAD_QUOTING, "KEEP"),
        (R.replace('["a"]', '["a]'), AnswerProblem.BAD_QUOTING, None),
        (R.replace('["a"]', "[“a”]"), AnswerProblem.BAD_QUOTING, None),
        (R.replace('["a"]', '[r"a"]'), AnswerProblem.BAD_QUOTING, None),
        (R.replace('["a"]', '["a" "c"]'), AnswerProblem.BAD_QUOTING, "KEEP"),
        (R.replace('["a"]', '["\\d"]'), AnswerProblem.BAD_QUOTING, None),
        (R.replace('["a"]', '"""a"""'), AnswerProblem.BAD_QUOTING, None),
        (R.replace('np.array(["a"])', '["a"]'), AnswerProblem.BAD_VALUE, "KEEP"),
        (R.replace('np.array(["a"])', '"a"'), AnswerProblem.BAD_VALUE, "KEEP"),
        (R.replace('np.array(["a"])', 'np.array("a")'), AnswerProblem.BAD_VALUE, "KEEP"),
        (R.replace('np.array(["a"])', 'numpy.array(["a"])'), AnswerProblem.BAD_VALUE, "KEEP"),
        (R.replace('np.array(["a"])', 'np.array(["a"]'), AnswerProblem.BAD_VALUE, "KEEP"),
        (R.replace('np.array(["a"])', ""), AnswerProblem.BAD_VALUE, "KEEP"),
        (
            R.replace('NEW_KEYWORDS = np.array(["tall grass"])', ""),
            AnswerProblem.MISSING_VARIABLE,
            "NEW_KEYWORDS",
        ),
        (R.replace("KEEP =", "KEPT ="), AnswerProblem.UNKNOWN_VARIABLE, "KEPT"),
        (R + 'KEEP = np.array(["a"])\n', AnswerProblem.DUPLICATE_VARIABLE, "KEEP"),
        (R.replace('["a"]', '["a", "b"]'), AnswerProblem.INCONSISTENT, "KEEP"),
        (
            R.replace('["ground"]', '["ground", "both"]'),
            AnswerProblem.LENGTH_MISMATCH,
            "REQUIRED_PLATFORM",
        ),
        (R.replace('["ground"]', "[]"), AnswerProblem.LENGTH_MISMATCH, "REQUIRED_PLATFORM"),
        (R.replace('["ground"]', '["air"]'), AnswerProblem.UNKNOWN_LABEL, "REQUIRED_PLATFORM"),
        (
            R.replace('["ground"]', '["ground robot"]'),
            AnswerProblem.UNKNOWN_LABEL,
            "REQUIRED_PLATFORM",
        ),
        (R.replace('["a"]', '["d"]'), AnswerProblem.UNKNOWN_MASK, "KEEP"),
        (R.replace('["a"]', '["mask a"]'), AnswerProblem.UNKNOWN_MASK, "KEEP"),
        (R.replace('"remove wrong', '"keep'), AnswerProblem.INCONSISTENT, "KEEP"),
        (R.replace('"remove wrong - a', '"a'), AnswerProblem.BAD_VALUE, "REVIEW"),
        (
            R.replace(', "remove wrong - a shadow with nothing behind it."', ""),
            AnswerProblem.LENGTH_MISMATCH,
            "REVIEW",
        ),
        (
            R.replace('["concrete wall"]', '["concrete wall", "stone wall"]'),
            AnswerProblem.INCONSISTENT,
            "UPDATED_KEYWORDS",
        ),
        (
            R.replace('["tall grass"]', '["tall grass, dense bushes"]'),
            AnswerProblem.BAD_KEYWORD,
            "NEW_KEYWORDS",
        ),
        (R.replace('["tall grass"]', '["  "]'), AnswerProblem.BAD_KEYWORD, "NEW_KEYWORDS"),
    ],
)
def test_every_malformed_review_is_rejected_with_its_class(text, expected, variable) -> None:
    with pytest.raises(AnswerFormatError) as info:
        parse_review_answer(text, n_masks=3)
    err = info.value
    assert err.problem is expected, str(err)
    if variable is not None:
        assert err.variable == variable, str(err)
        assert variable in str(err)


def test_keep_out_of_order_or_repeated_is_an_order_error() -> None:
    text = R.replace('"remove wrong', '"keep').replace('["a"]', '["c", "a"]')
    text = text.replace('["ground"]', '["ground", "either"]')
    assert problem(parse_review_answer, text, n_masks=3) is AnswerProblem.ORDER
    text2 = R.replace('["a"]', '["a", "a"]').replace('["ground"]', '["ground", "ground"]')
    assert problem(parse_review_answer, text2, n_masks=3) is AnswerProblem.ORDER


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('TEXT_PROMPT = "a . b ."\nEXPLANATIONS = np.array(["x"])', AnswerProblem.LENGTH_MISMATCH),
        (
            'TEXT_PROMPT = "tree canopy, bushes"\nEXPLANATIONS = np.array(["x"])',
            AnswerProblem.BAD_KEYWORD,
        ),
        (
            'TEXT_PROMPT = "tree canopy .. bushes ."\nEXPLANATIONS = np.array(["x", "y"])',
            AnswerProblem.BAD_KEYWORD,
        ),
        (
            'TEXT_PROMPT = np.array(["tree canopy"])\nEXPLANATIONS = np.array(["x"])',
            AnswerProblem.BAD_VALUE,
        ),
        ('TEXT_PROMPT = "tree canopy ."\nEXPLANATIONS = "x"', AnswerProblem.BAD_VALUE),
        ('TEXT_PROMPT = "tree canopy ."', AnswerProblem.MISSING_VARIABLE),
        (
            'TEXT_PROMPT = "tree canopy ."\nEXPLANATIONS = np.array(["x"])\n'
            'REQUIRED_PLATFORM = np.array(["ground"])',
            AnswerProblem.UNKNOWN_VARIABLE,
        ),
        ('TEXT_PROMPT = "tree canopy ." EXPLANATIONS = np.array(["x"])', AnswerProblem.STRAY_TEXT),
        ("TEXT_PROMPT = tree canopy\nEXPLANATIONS = np.array([])", AnswerProblem.BAD_QUOTING),
        ('TEXT_PROMPT = "tree canopy .\nEXPLANATIONS = np.array(["x"])', AnswerProblem.BAD_QUOTING),
        ('TEXT_PROMPT: "tree canopy ."\nEXPLANATIONS = np.array(["x"])', AnswerProblem.STRAY_TEXT),
        ('{"TEXT_PROMPT": "tree canopy ."}', AnswerProblem.STRAY_TEXT),
    ],
)
def test_every_malformed_keyword_answer_is_rejected(text, expected) -> None:
    assert problem(parse_keyword_answer, text) is expected


def test_single_pass_label_problems() -> None:
    base = 'TEXT_PROMPT = "tree canopy . building wall ."\nEXPLANATIONS = np.array(["x", "y"])\n'
    ok = parse_single_pass_answer(base + 'REQUIRED_PLATFORM = np.array(["ground", "either"])')
    assert ok.platforms == (PlatformLabel.GROUND, PlatformLabel.EITHER)
    bad = [
        ('REQUIRED_PLATFORM = np.array(["ground"])', AnswerProblem.LENGTH_MISMATCH),
        ('REQUIRED_PLATFORM = np.array(["ground", "drone"])', AnswerProblem.UNKNOWN_LABEL),
        ('REQUIRED_PLATFORM = np.array(["ground", ""])', AnswerProblem.UNKNOWN_LABEL),
    ]
    for tail, expected in bad:
        assert problem(parse_single_pass_answer, base + tail) is expected


def test_error_message_names_line_variable_and_what_is_valid() -> None:
    with pytest.raises(AnswerFormatError) as info:
        parse_review_answer(R.replace('["ground"]', '["air"]'), n_masks=3)
    msg = str(info.value)
    assert "line 3" in msg and "REQUIRED_PLATFORM" in msg and "ground, either, both" in msg


# --- fuzzing ------------------------------------------------------------------------

WORD = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789-'/&", min_size=1, max_size=8)
KEYWORD = st.lists(WORD, min_size=1, max_size=3).map(" ".join)
# Free text: anything, quotes, backslashes, newlines and non-ASCII included.
FREE = st.text(st.characters(exclude_categories=("Cs",)), max_size=40)
LABEL = st.sampled_from(PLATFORM_LABELS)


@st.composite
def keyword_answers(draw) -> KeywordAnswer:
    kws = tuple(draw(st.lists(KEYWORD, max_size=5)))
    return KeywordAnswer(keywords=kws, explanations=tuple(draw(FREE) for _ in kws))


@st.composite
def single_pass_answers(draw) -> SinglePassAnswer:
    k = draw(keyword_answers())
    return SinglePassAnswer(
        keywords=k.keywords,
        explanations=k.explanations,
        platforms=tuple(draw(LABEL) for _ in k.keywords),
    )


@st.composite
def review_answers(draw) -> tuple[ReviewAnswer, int]:
    n = draw(st.integers(0, 8))
    verdicts = [draw(st.sampled_from(["keep", "remove bad", "remove wrong"])) for _ in range(n)]
    letters = "abcdefghijklmnopqrstuvwxyz"
    keep = tuple(letters[i] for i, v in enumerate(verdicts) if v == "keep")
    n_bad = verdicts.count("remove bad")
    sep = draw(st.sampled_from([" - ", ": ", " -- ", ", ", " "]))
    return (
        ReviewAnswer(
            reviews=tuple(v + sep + draw(FREE) for v in verdicts),
            keep=keep,
            platforms=tuple(draw(LABEL) for _ in keep),
            updated_keywords=tuple(draw(st.lists(KEYWORD, max_size=n_bad))),
            new_keywords=tuple(draw(st.lists(KEYWORD, max_size=3))),
        ),
        n,
    )


@given(keyword_answers())
def test_keyword_answers_round_trip(a: KeywordAnswer) -> None:
    assert parse_keyword_answer(format_keyword_answer(a)) == a


@given(single_pass_answers())
def test_single_pass_answers_round_trip(a: SinglePassAnswer) -> None:
    assert parse_single_pass_answer(format_single_pass_answer(a)) == a


@given(review_answers())
def test_review_answers_round_trip(an: tuple[ReviewAnswer, int]) -> None:
    a, n = an
    assert parse_review_answer(format_review_answer(a), n_masks=n) == a


@given(st.text(max_size=300), st.integers(0, 26))
@example("TEXT_PROMPT = np.array([", 0)
@example('KEEP = np.array(["', 1)
@example("```\n```", 0)
def test_arbitrary_text_never_crashes_the_parser(text: str, n: int) -> None:
    for parse in (parse_keyword_answer, parse_single_pass_answer):
        try:
            parse(text)
        except AnswerFormatError as exc:
            assert str(exc)
    try:
        parse_review_answer(text, n_masks=n)
    except AnswerFormatError as exc:
        assert str(exc)


def _mutations(text: str, draw) -> str:
    """A mutation that always makes a canonical review answer invalid."""
    lines = text.rstrip("\n").split("\n")
    kind = draw(st.sampled_from(["drop", "dup", "prose", "truncate", "unquote", "label", "mask"]))
    if kind == "drop":
        i = draw(st.integers(0, len(lines) - 1))
        return "\n".join(lines[:i] + lines[i + 1 :])
    if kind == "dup":
        i = draw(st.integers(0, len(lines) - 1))
        return "\n".join([*lines, lines[i]])
    if kind == "prose":
        prose = draw(st.sampled_from(["Here you go:", "Answer", "OK.", "# note", "Note: done"]))
        where = draw(st.sampled_from(["before", "after"]))
        return f"{prose}\n{text}" if where == "before" else f"{text}\n{prose}"
    if kind == "truncate":
        cut = text.rstrip("\n").rindex(")")
        return text[: draw(st.integers(0, cut))]
    if kind == "unquote":
        i = draw(st.integers(0, len(lines) - 1))
        return "\n".join(
            [*lines[:i], lines[i].replace("np.array([", "np.array([x, ", 1), *lines[i + 1 :]]
        )
    if kind == "label":
        return text.replace(
            "REQUIRED_PLATFORM = np.array([", 'REQUIRED_PLATFORM = np.array(["air", ', 1
        )
    # "mask": a letter that does not exist
    return text.replace("KEEP = np.array([", 'KEEP = np.array(["zz", ', 1)


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(review_answers(), st.data())
def test_mutated_review_answers_are_always_rejected_clearly(an, data) -> None:
    a, n = an
    text = _mutations(format_review_answer(a), data.draw)
    assume(text.strip())  # "truncate" to nothing is the EMPTY class, tested above
    with pytest.raises(AnswerFormatError) as info:
        parse_review_answer(text, n_masks=n)
    assert info.value.problem in AnswerProblem and str(info.value)


@given(single_pass_answers(), st.data())
def test_mutated_single_pass_answers_are_always_rejected(a, data) -> None:
    text = format_single_pass_answer(a)
    lines = text.rstrip("\n").split("\n")
    kind = data.draw(st.sampled_from(["drop", "dup", "prose", "truncate", "extra"]))
    if kind == "drop":
        i = data.draw(st.integers(0, 2))
        text = "\n".join(lines[:i] + lines[i + 1 :])
    elif kind == "dup":
        text = "\n".join([*lines, lines[data.draw(st.integers(0, 2))]])
    elif kind == "prose":
        text = "Result:\n" + text
    elif kind == "truncate":
        text = text[: data.draw(st.integers(1, text.rstrip().rindex(")")))]
    else:  # one more label than keywords
        text = text.replace(
            "REQUIRED_PLATFORM = np.array([", 'REQUIRED_PLATFORM = np.array(["both", ', 1
        )
    with pytest.raises(AnswerFormatError):
        parse_single_pass_answer(text)
