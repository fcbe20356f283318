"""The import rule of docs/ARCHITECTURE.md, checked on every module of the product.

Each package may import only the packages listed for it (its own included); the pure perception
core and the planners also stay away from I/O libraries. Imports inside functions count too: a lazy
import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# package prefix -> project packages it may import (longest prefix wins)
ALLOWED: dict[str, tuple[str, ...]] = {
    "daemon.perception": ("daemon.perception", "schemas.vocab"),
    "daemon.node": ("daemon.node", "daemon.perception", "schemas", "primitives"),
    "daemon.training": ("daemon.training", "daemon.perception", "schemas", "sim"),
    "daemon.cli": ("daemon", "schemas", "sim", "primitives"),
    "daemon": ("daemon",),
    "schemas": ("schemas",),
    "primitives": ("primitives", "schemas.vocab"),
    "sim": ("sim", "schemas", "primitives"),
}
PROJECT = ("daemon", "schemas", "primitives", "sim", "bench", "tests")
# third-party I/O that the pure packages must not touch
IO_LIBRARIES = ("zenoh", "rerun", "pybullet", "sqlite3", "socket", "rosbags")
PURE = ("daemon.perception", "primitives")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


def _rule_for(module: str) -> tuple[str, tuple[str, ...]]:
    best = max((p for p in ALLOWED if module == p or module.startswith(p + ".")), key=len)
    return best, ALLOWED[best]


def _within(name: str, packages: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


PRODUCT_FILES = sorted(p for top in ("daemon", "schemas", "primitives", "sim")
                       for p in (REPO / top).rglob("*.py"))


def test_every_product_module_has_a_rule():
    assert PRODUCT_FILES, "no product modules found"
    for path in PRODUCT_FILES:
        _rule_for(_module_name(path))  # raises ValueError (max of nothing) if none applies


@pytest.mark.parametrize("path", PRODUCT_FILES, ids=lambda p: str(p.relative_to(REPO)))
def test_imports_follow_the_layering(path):
    module = _module_name(path)
    rule, allowed = _rule_for(module)
    wrong = [f"line {line}: {name}" for line, name in _imports(path)
             if _within(name, PROJECT) and not _within(name, allowed)]
    assert not wrong, (f"{module} ({rule}) may import only {', '.join(allowed)} of the project's "
                       f"packages; it imports {'; '.join(wrong)}. Move the shared piece to schemas/ "
                       "or to the lower package (docs/ARCHITECTURE.md).")
    if _within(module, PURE):
        io = [f"line {line}: {name}" for line, name in _imports(path) if _within(name, IO_LIBRARIES)]
        assert not io, f"{module} is pure (no I/O) but imports {'; '.join(io)}"


def test_the_wire_vocabulary_has_one_home():
    import typing

    from schemas import vocab, wire

    assert typing.get_args(wire.Mode) == vocab.MODES
    assert set(vocab.FLAT_MODES) == set(vocab.MODES) - {"bunched"}


def test_the_rule_catches_a_wrong_arrow(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from sim.cell import bullet\n    import zenoh\n")
    names = [name for _, name in _imports(bad)]
    assert names == ["sim.cell", "zenoh"]
    _, allowed = _rule_for("daemon.node.service")
    assert not _within("sim.cell", allowed)
    assert _rule_for("daemon.perception.texture.lbp")[0] == "daemon.perception"
