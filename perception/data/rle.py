"""COCO run-length encoding of binary masks (what pycocotools reads and writes).

Counts alternate background/foreground runs over the mask in column-major order,
starting with background; the compressed string form packs each run, as a delta from
the run two before, in 5-bit groups.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from coglance.errors import PerceptionError

__all__ = ["rle_decode", "rle_encode"]


def rle_decode(rle: Mapping[str, Any]) -> np.ndarray:
    """A COCO RLE (compressed string or list counts) → ``(h, w)`` bool mask.

    Counts alternate background/foreground runs over the mask in column-major order,
    starting with background.
    """
    try:
        h, w = (int(v) for v in rle["size"])
        counts = rle["counts"]
    except (KeyError, TypeError, ValueError) as exc:
        raise PerceptionError(f"RLE needs 'size': [h, w] and 'counts', got {rle!r}") from exc
    if isinstance(counts, str | bytes):
        runs = _counts_from_string(counts.decode() if isinstance(counts, bytes) else counts)
    else:
        runs = [int(c) for c in counts]
    if sum(runs) != h * w or any(r < 0 for r in runs):
        raise PerceptionError(f"RLE counts sum to {sum(runs)}, expected h*w = {h * w}")
    flat = np.zeros(h * w, bool)
    pos = 0
    for i, r in enumerate(runs):
        if i % 2 == 1:
            flat[pos : pos + r] = True
        pos += r
    return flat.reshape(w, h).T


def rle_encode(mask: np.ndarray) -> dict[str, Any]:
    """A bool mask → COCO compressed RLE ``{"size": [h, w], "counts": str}``."""
    m = np.asarray(mask, bool)
    h, w = m.shape
    flat = m.T.reshape(-1)
    edges = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    runs = np.diff(np.concatenate([[0], edges, [flat.size]])).astype(int).tolist()
    if flat.size and flat[0]:
        runs = [0, *runs]  # counts start with a background run
    return {"size": [h, w], "counts": _counts_to_string(runs)}


def _counts_from_string(s: str) -> list[int]:
    # pycocotools' rleFrString: 5-bit groups, 0x20 = more, 0x10 = sign; deltas from m-2.
    runs: list[int] = []
    p = 0
    while p < len(s):
        x = 0
        k = 0
        more = True
        while more:
            if p >= len(s):
                raise PerceptionError("RLE counts string is truncated")
            c = ord(s[p]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(runs) > 2:
            x += runs[-2]
        runs.append(x)
    return runs


def _counts_to_string(runs: list[int]) -> str:
    out = []
    for i, r in enumerate(runs):
        x = r - runs[i - 2] if i > 2 else r
        more = True
        while more:
            c = x & 0x1F
            x >>= 5
            more = (x != -1) if (c & 0x10) else (x != 0)
            if more:
                c |= 0x20
            out.append(chr(c + 48))
    return "".join(out)
