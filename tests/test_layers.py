"""The shape of ``src/ptnet``: imports run down the layers only, no module imports itself back
through others, and no function body is longer than a screen."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "ptnet"

LAYERS = (
    ("ptnet.config_checks",),
    ("ptnet.metrics",),
    ("ptnet.data",),
    ("ptnet.models",),
    ("ptnet.losses",),
    ("ptnet.lit_module", "ptnet.checkpoint", "ptnet.runtime", "ptnet.viz"),
    ("ptnet.tools",),
    ("ptnet.tasks",),
)
"""Lowest first: a module may import its own layer and the ones below (README, Layout)."""

MAX_FUNCTION_LINES = 80


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, ast.Module]:
    return {module_name(p): ast.parse(p.read_text()) for p in sorted(PACKAGE.rglob("*.py"))}


def imported(tree: ast.Module) -> set[str]:
    """The ``ptnet`` modules a module imports, at its top or inside functions."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return {name for name in names if name == "ptnet" or name.startswith("ptnet.")}


def layer(module: str) -> int | None:
    for index, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return index
    return None


def test_every_module_has_a_layer():
    assert [m for m in modules() if m != "ptnet" and layer(m) is None] == []


def test_imports_run_down_the_layers():
    upward = [
        f"{module} -> {name}"
        for module, tree in modules().items()
        for name in imported(tree)
        if module != "ptnet" and layer(name) is not None and layer(name) > layer(module)
    ]
    assert upward == []


def test_no_import_cycle():
    graph = {module: imported(tree) for module, tree in modules().items()}
    cycles, state = [], {}

    def visit(module: str, trail: list[str]) -> None:
        state[module] = "open"
        for name in sorted(graph.get(module, ())):
            if state.get(name) == "open":
                cycles.append(" -> ".join([*trail[trail.index(name) :], name]))
            elif name in graph and name not in state:
                visit(name, [*trail, name])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []


def body_lines(function: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of a function's body without its docstring."""
    body = function.body
    if isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
        if len(body) == 1:
            return 0
        body = body[1:]
    return function.end_lineno - body[0].lineno + 1


def test_no_function_body_is_longer_than_a_screen():
    long = [
        f"{module}.{node.name}: {body_lines(node)} lines"
        for module, tree in modules().items()
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and body_lines(node) > MAX_FUNCTION_LINES
    ]
    assert long == []


@pytest.mark.parametrize(
    "source",
    ["from ptnet.tasks.train import run\n", "def f():\n    from ptnet.tools import bench\n"],
)
def test_the_layer_rule_sees_upward_imports_also_inside_functions(source):
    names = imported(ast.parse(source))
    assert any(layer(name) > layer("ptnet.data.cache") for name in names)
