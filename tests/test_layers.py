"""The data flow of the package, read from the import statements (AST, no execution).

spec → verify → certificate → sim → reports, and the independent checker (``verify.check``, ``verify.checkchain``,
``verify.checkcore``, ``verify.armball``) is a leaf: nothing imports it, and it imports none of the producer's
modules (only the shared format, exact-arithmetic and argument modules, which are stdlib / python-flint /
jsonschema only) — except inside the functions of the optional ``--rederive``, which re-runs the producer on
purpose.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKER = {"verify.check", "verify.checkchain", "verify.checkcore", "verify.checkloewner", "verify.armball"}
SHARED = {"verify.args", "verify.certificate", "verify.exact", "verify.schema"}  # what the checker may use
REDERIVE = {"rederive", "bounds_at_rederived", "paper_procedure_at"}  # --rederive: the producer on purpose


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, skip: frozenset[str] = frozenset()) -> set[str]:
    """Absolute names of the project modules ``path`` imports (relative imports resolved; lazy ones included,
    except inside the functions named in ``skip``)."""
    mod = _module(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skipped = {id(n) for f in ast.walk(tree) if isinstance(f, ast.FunctionDef) and f.name in skip
               for n in ast.walk(f)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            name = node.module or ""
            full = (f"{base}.{name}" if name else base) if node.level else name
            out.add(full)
            out.update(f"{full}.{a.name}" for a in node.names)  # `from . import check`
    return {m for m in out if m.split(".")[0] in ("verify", "sim", "reports")}


SOURCES = sorted(p for d in ("verify", "sim", "reports") for p in (ROOT / d).rglob("*.py"))


def _project(names: set[str]) -> set[str]:
    known = {_module(p) for p in SOURCES}
    return {n for n in names if n in known}


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: _module(p))
def test_nothing_imports_the_checker(path):
    if _module(path) in CHECKER:
        return
    assert not (_imports(path) & CHECKER), f"{_module(path)} imports the independent checker"


@pytest.mark.parametrize("name", sorted(CHECKER))
def test_the_checker_imports_only_shared_modules(name):
    path = ROOT / (name.replace(".", "/") + ".py")
    used = _project(_imports(path, frozenset(REDERIVE))) - CHECKER - {"verify"}
    assert used <= SHARED, f"{name} imports producer modules {sorted(used - SHARED)}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: _module(p))
def test_data_flows_one_way(path):
    """verify never imports sim or reports; sim never imports reports."""
    layer = _module(path).split(".")[0]
    later = {"verify": ("sim", "reports"), "sim": ("reports",), "reports": ()}[layer]
    bad = {m for m in _imports(path) if m.split(".")[0] in later}
    assert not bad, f"{_module(path)} imports {sorted(bad)} (data flows spec → verify → sim → reports)"
