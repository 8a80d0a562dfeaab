"""The run's event log: one JSON object per line in ``runs/<id>/events.jsonl``.

Every transition, prediction, certification, plan revision, upload, request and its
resolution is appended as it happens and flushed at once, so a crash or Ctrl-C loses
nothing already logged. Each line carries ``seq`` (0, 1, …), ``t_s`` (mission time
from the injected clock), ``wall`` (UTC ISO time) and ``type``.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TextIO

__all__ = ["EventLog", "read_events", "to_jsonable"]


def to_jsonable(value: Any) -> Any:
    """Plain JSON data for dataclasses, enums, paths, numpy scalars/arrays, tuples."""
    if isinstance(value, enum.Enum):
        return value.value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: to_jsonable(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if not f.name.startswith("_")
        }
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        items = [to_jsonable(v) for v in value]
        return sorted(items, key=str) if isinstance(value, set | frozenset) else items
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float):
        return None if not math.isfinite(value) else value
    if hasattr(value, "tolist"):  # numpy
        return to_jsonable(value.tolist())
    return value


class EventLog:
    """Append-only JSONL writer.

    Parameters
    ----------
    path
        File to create (its directory must exist).
    clock
        Mission time in seconds (injected; the runner owns the clock).
    """

    def __init__(self, path: Path, *, clock: Callable[[], float]) -> None:
        self.path = Path(path)
        self._clock = clock
        self._fh: TextIO | None = self.path.open("a", encoding="utf-8")
        self._seq = 0
        self.counts: dict[str, int] = {}

    def emit(self, type_: str, **fields: Any) -> dict[str, Any]:
        """Append one event and flush it; return the record written."""
        if self._fh is None:
            raise RuntimeError(f"event log {self.path} is closed")
        record = {
            "seq": self._seq,
            "t_s": round(float(self._clock()), 4),
            "wall": dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"),
            "type": type_,
            **{k: to_jsonable(v) for k, v in fields.items()},
        }
        self._fh.write(json.dumps(record, allow_nan=False) + "\n")
        self._fh.flush()
        self._seq += 1
        self.counts[type_] = self.counts.get(type_, 0) + 1
        return record

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> EventLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_events(path: Path) -> Iterator[dict[str, Any]]:
    """The events of a log, in order."""
    with Path(path).open(encoding="utf-8") as fh:
        for line in fh:
            if line.strip():
                yield json.loads(line)
