"""Intra-route polish: never worse, same stops, same ends; untangles crossings."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coglance.fleet.routing_polish import polish_path


def length(c, seq) -> int:
    return int(sum(c[a, b] for a, b in itertools.pairwise(seq)))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 14))
def test_polish_keeps_the_stops_and_ends_and_never_lengthens(seed, n) -> None:
    rng = np.random.default_rng(seed)
    c = rng.integers(0, 1000, size=(n + 2, n + 2))  # asymmetric on purpose
    seq = [0, *rng.permutation(np.arange(2, n + 2)).tolist(), 1]
    out = polish_path(c, seq)
    assert out[0] == 0 and out[-1] == 1 and sorted(out) == sorted(seq)
    assert length(c, out) <= length(c, seq)


def test_polish_untangles_points_on_a_line() -> None:
    xs = np.array([0.0, 100.0, *range(10, 100, 10)])  # start 0, end 100, stops between
    c = np.rint(np.abs(xs[:, None] - xs[None, :]) * 100).astype(np.int64)
    rng = np.random.default_rng(1)
    seq = [0, *rng.permutation(np.arange(2, len(xs))).tolist(), 1]
    out = polish_path(c, seq)
    assert [xs[i] for i in out] == sorted(xs)  # the only optimum: west to east
