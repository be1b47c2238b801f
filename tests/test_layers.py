"""The shape of ``src/ptnet``: imports run down the layers only, no module imports itself back
through others, no function body is longer than a screen, the contracts between the data and
the models live in ``ptnet.contracts``, and a file over 600 lines says why it is one job."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "ptnet"

LAYERS = (
    ("ptnet.config_checks",),
    ("ptnet.metrics",),
    ("ptnet.contracts",),
    ("ptnet.data",),
    ("ptnet.models",),
    ("ptnet.losses",),
    ("ptnet.lit_module", "ptnet.checkpoint", "ptnet.runtime", "ptnet.viz"),
    ("ptnet.tools",),
    ("ptnet.tasks",),
)
"""Lowest first: a module may import its own layer and the ones below (docs/design.md, Layout)."""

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


CONTRACTS = {
    "GoalFrame": "ptnet.contracts.goal_frame",
    "goal_frame": "ptnet.contracts.goal_frame",
    "LeaderState": "ptnet.contracts.leader",
    "no_leaders": "ptnet.contracts.leader",
    "FALLBACK_REASONS": "ptnet.contracts.fallback",
    "check_fallback_policy": "ptnet.contracts.fallback",
}
"""What the data builds and the models read, each in its one module of ``ptnet.contracts``."""


def defined(tree: ast.Module) -> set[str]:
    """The names a module defines at its top level: classes, functions, assignments."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
    return names


def contract_imports(tree: ast.Module) -> list[tuple[str, str]]:
    """``(name, module)`` of each contract name a module imports from a ``ptnet`` module."""
    return [
        (alias.name, node.module)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
        for alias in node.names
        if alias.name in CONTRACTS and f"{node.module}.{alias.name}" != CONTRACTS[alias.name]
        if node.module == "ptnet" or node.module.startswith("ptnet.")
    ]


def test_the_contracts_are_defined_in_ptnet_contracts_only():
    found = modules()
    places = {
        name: sorted(m for m, tree in found.items() if name in defined(tree)) for name in CONTRACTS
    }
    assert places == {name: [module] for name, module in CONTRACTS.items()}


def test_the_models_import_the_contracts_from_ptnet_contracts():
    found = modules()
    wrong = [
        f"{module}: {name} from {source}"
        for module, tree in found.items()
        for name, source in contract_imports(tree)
        if source != CONTRACTS[name]
    ]
    assert wrong == []
    read = {
        name
        for module, tree in found.items()
        if module.startswith("ptnet.models.")
        for name, _ in contract_imports(tree)
    }
    assert {"GoalFrame", "LeaderState", "FALLBACK_REASONS"} <= read


MAX_FILE_LINES = 600
ONE_JOB = "One job, one file"
"""What the first paragraph of a longer file's module docstring says, with its reason."""


def test_a_file_over_600_lines_says_in_its_first_lines_why_it_is_one_job():
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        lines = len(text.splitlines())
        first = (ast.get_docstring(ast.parse(text)) or "").split("\n\n")[0]
        if lines > MAX_FILE_LINES and ONE_JOB not in first:
            long.append(f"{path.relative_to(PACKAGE)}: {lines} lines")
    assert long == []
