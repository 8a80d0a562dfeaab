"""The import rules of DESIGN.md, checked on the source so they cannot rot.

* ``uq/`` imports only numpy/scipy (and the project's error tree).
* ``fleet/``, ``perception/`` and ``uq/`` never import ``mission/``; they import each
  other only through ``fleet.geo`` (frames) — and the error tree in ``coglance``.
* Nothing outside the CLI wiring (``mission/commands``, ``mission/cli.py``) and the
  tests imports ``sim/``.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("coglance", "mission", "fleet", "perception", "uq", "sim")
STDLIB = set(sys.stdlib_module_names)


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def sources(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


@pytest.mark.parametrize("path", sources("uq"), ids=lambda p: str(p.relative_to(REPO)))
def test_uq_is_pure_statistics(path: Path) -> None:
    allowed_roots = {"numpy", "scipy", "coglance", "uq"} | STDLIB
    # matplotlib is allowed only in the report module (figures), lazily imported.
    if path.name == "report.py":
        allowed_roots |= {"matplotlib"}
    bad = {m for m in imports_of(path) if m.split(".")[0] not in allowed_roots}
    assert not bad, f"{path.name} imports {sorted(bad)}"


@pytest.mark.parametrize("package", ["fleet", "perception", "uq"])
def test_core_packages_do_not_import_mission_or_each_others_internals(package: str) -> None:
    for path in sources(package):
        for m in imports_of(path):
            root = m.split(".")[0]
            assert root != "mission", f"{path} imports {m}"
            assert root != "sim", f"{path} imports {m}"
            if root in PACKAGES and root not in (package, "coglance"):
                assert m == "fleet.geo", f"{path} imports {m}; only fleet.geo is shared"


def test_only_cli_wiring_imports_sim() -> None:
    for package in ("mission", "fleet", "perception", "uq", "coglance"):
        for path in sources(package):
            rel = path.relative_to(REPO).as_posix()
            if rel.startswith("mission/commands/") or rel == "mission/cli.py":
                continue
            if rel.startswith("mission/") and "sim_wiring" in path.name:
                continue
            sims = {m for m in imports_of(path) if m.split(".")[0] == "sim"}
            assert not sims, f"{rel} imports {sorted(sims)}"
