"""Score files (.npz, .csv): round trips and errors that name the row."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.uq.scores import ScoresFileError, load_scores, save_scores, split_scores
from coglance.uq.synthetic import cifar_like
from tests.uq.conftest import ALLOCATION


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_round_trip(tmp_path: Path, suffix: str) -> None:
    p, y = cifar_like(50, seed=0, n_classes=3)
    correct = np.arange(50) % 3 != 0
    path = save_scores(tmp_path / f"s{suffix}", p, y, class_names=ALLOCATION, correct=correct)
    s = load_scores(path)
    assert np.array_equal(s.probs, p) and np.array_equal(s.labels, y)
    assert s.class_names == ALLOCATION and np.array_equal(s.correct, correct)


def test_csv_with_index_columns_and_no_correct_column(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("p_0,p_1,label\n0.7,0.3,0\n\n0.2,0.8,1\n")
    s = load_scores(path)
    assert s.class_names == ("0", "1") and s.correct is None and len(s) == 2
    assert load_scores(path, class_names=["no", "yes"]).class_names == ("no", "yes")


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("p_a,p_b,label\n0.5,0.5,0\n0.5,nan,1\n", "line 3 is not finite"),
        ("p_a,p_b,label\n0.5,0.5,0\n0.6,0.6,1\n", "line 3 sums to 1.2"),
        ("p_a,p_b,label\n0.5,0.5,0\n\n0.5,0.5,2\n", "line 4 is 2; labels must be integers in 0..1"),
        ("p_a,p_b,label\n0.5,0.5,zero\n", "line 2: label 'zero'"),
        ("p_a,p_b,label\n0.5,0.5\n", "line 2 has 2 fields"),
        ("p_a,p_b,label,correct\n0.5,0.5,1,maybe\n", "line 2: correct 'maybe'"),
        ("p_a,label\n1.0,0\n", "at least two p_<class>"),
        ("p_a,p_b,label,extra\n0.5,0.5,0,1\n", "unknown columns"),
        ("p_a,p_b,label\n", "no data rows"),
        ("", "empty file"),
    ],
)
def test_bad_csv_is_refused_naming_the_line(tmp_path: Path, body: str, match: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(body)
    with pytest.raises(ScoresFileError, match=match) as info:
        load_scores(path)
    assert str(path) in str(info.value)


def test_bad_npz_is_refused(tmp_path: Path) -> None:
    p = np.full((30, 3), 1 / 3)
    np.savez(tmp_path / "nolabels.npz", probs=p)
    with pytest.raises(ScoresFileError, match="missing array 'labels'"):
        load_scores(tmp_path / "nolabels.npz")
    p[7, 0] = np.nan
    np.savez(tmp_path / "nan.npz", probs=p, labels=np.zeros(30, int))
    with pytest.raises(ScoresFileError, match="probs row 7 is not finite"):
        load_scores(tmp_path / "nan.npz")
    np.savez(
        tmp_path / "names.npz",
        probs=np.full((3, 3), 1 / 3),
        labels=[0, 1, 2],
        class_names=["a", "b"],
    )
    with pytest.raises(ScoresFileError, match="2 names but the scores have 3"):
        load_scores(tmp_path / "names.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ScoresFileError, match="not a readable"):
        load_scores(tmp_path / "junk.npz")
    with pytest.raises(ScoresFileError, match="no such file"):
        load_scores(tmp_path / "absent.npz")
    with pytest.raises(ScoresFileError, match="unknown score format"):
        (tmp_path / "x.txt").write_text("1")
        load_scores(tmp_path / "x.txt")


def test_split_is_seeded_and_disjoint() -> None:
    p, y = cifar_like(1000, seed=0)
    from coglance.uq.scores import Scores

    s = Scores(probs=p, labels=y, class_names=None)  # type: ignore[arg-type]
    cal, test = split_scores(s, 0.3, seed=7)
    cal2, test2 = split_scores(s, 0.3, seed=7)
    assert test is not None and test2 is not None
    assert len(test) == 300 and len(cal) == 700
    assert np.array_equal(cal.probs, cal2.probs) and np.array_equal(test.labels, test2.labels)
    assert not set(map(tuple, cal.probs)) & set(map(tuple, test.probs))
    assert split_scores(s, 0.0, seed=0)[1] is None
    with pytest.raises(CalibrationError):
        split_scores(s, 1.0, seed=0)
