"""The layering rules (docs/architecture.md), checked on the source so they cannot rot.

Everything installs under the one ``coglance`` namespace: ``coglance/`` itself (the
error tree, the shared vocabulary), and the repository's top-level folders mapped as
its subpackages (``mission/`` is ``coglance.mission`` …).

* Source and tests import the project only as ``coglance.…``, never a bare top-level
  ``mission``, ``fleet``, ``perception``, ``uq`` or ``sim`` (those would be second copies).
* ``uq`` imports only numpy/scipy and the root package.
* ``fleet``, ``perception`` and ``uq`` never import ``mission`` or ``sim``; they import
  each other only through ``coglance.fleet.geo`` (frames).
* ``sim`` never imports ``mission`` (world settings live in the root package).
* Nothing outside the CLI wiring (``mission/commands``, ``mission/cli.py``,
  ``mission/sim_wiring.py``) and the tests imports ``sim``.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SUBPACKAGES = ("mission", "fleet", "perception", "uq", "sim")
STDLIB = set(sys.stdlib_module_names)


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            if node.module == "coglance":  # from coglance import uq
                out.update(f"coglance.{a.name}" for a in node.names)
    return out


def layer(module: str) -> str | None:
    """The project layer a module name belongs to (``None``: not the project)."""
    parts = module.split(".")
    if parts[0] != "coglance":
        return None
    if len(parts) == 1:
        return "coglance"
    return parts[1] if parts[1] in SUBPACKAGES else "coglance"


def sources(folder: str) -> list[Path]:
    return sorted((REPO / folder).rglob("*.py"))


ALL = [p for f in ("coglance", *SUBPACKAGES, "tests", "bench") for p in sources(f)]


@pytest.mark.parametrize("path", ALL, ids=lambda p: str(p.relative_to(REPO)))
def test_the_project_is_imported_only_under_its_namespace(path: Path) -> None:
    bare = {m for m in imports_of(path) if m.split(".")[0] in SUBPACKAGES}
    assert not bare, f"{path.relative_to(REPO)} imports {sorted(bare)}; use coglance.<name>"


@pytest.mark.parametrize("path", sources("uq"), ids=lambda p: str(p.relative_to(REPO)))
def test_uq_is_pure_statistics(path: Path) -> None:
    allowed_roots = {"numpy", "scipy"} | STDLIB
    # matplotlib is allowed only in the report module (figures), lazily imported.
    if path.name == "report.py":
        allowed_roots |= {"matplotlib"}
    bad = {
        m
        for m in imports_of(path)
        if m.split(".")[0] not in allowed_roots and layer(m) not in ("coglance", "uq")
    }
    assert not bad, f"{path.name} imports {sorted(bad)}"


@pytest.mark.parametrize("package", ["fleet", "perception", "uq"])
def test_core_packages_do_not_import_mission_or_each_others_internals(package: str) -> None:
    for path in sources(package):
        for m in imports_of(path):
            lay = layer(m)
            assert lay not in ("mission", "sim"), f"{path} imports {m}"
            if lay in SUBPACKAGES and lay != package:
                assert m == "coglance.fleet.geo", f"{path} imports {m}; only fleet.geo is shared"


def test_sim_never_imports_mission() -> None:
    for path in sources("sim"):
        bad = {m for m in imports_of(path) if layer(m) == "mission"}
        assert not bad, f"{path.relative_to(REPO)} imports {sorted(bad)}"


def test_only_cli_wiring_imports_sim() -> None:
    for folder in ("coglance", "mission", "fleet", "perception", "uq"):
        for path in sources(folder):
            rel = path.relative_to(REPO).as_posix()
            if rel.startswith("mission/commands/") or rel in (
                "mission/cli.py",
                "mission/sim_wiring.py",
            ):
                continue
            sims = {m for m in imports_of(path) if layer(m) == "sim"}
            assert not sims, f"{rel} imports {sorted(sims)}"


def test_the_root_package_imports_no_subpackage_eagerly() -> None:
    """``import coglance`` (and its error tree) stays light: the public API is loaded on
    first use, so ``coglance.errors`` never pulls in MAVSDK, torch or onnxruntime."""
    for path in sources("coglance"):
        eager = {
            m
            for node in ast.parse(path.read_text()).body
            if isinstance(node, ast.Import | ast.ImportFrom)
            for m in imports_of_node(node)
            if layer(m) in SUBPACKAGES
        }
        assert not eager, f"{path.relative_to(REPO)} imports {sorted(eager)} at import time"


def imports_of_node(node: ast.Import | ast.ImportFrom) -> set[str]:
    if isinstance(node, ast.Import):
        return {a.name for a in node.names}
    if node.module is None or node.level:
        return set()
    if node.module == "coglance":
        return {f"coglance.{a.name}" for a in node.names}
    return {node.module}
