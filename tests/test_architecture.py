"""Architecture checks over the project's packages (issue #18), read with ``ast`` (nothing is imported).

* No import circles between the modules of ``jaxdem``, ``surrogate`` and ``inference``. Every import counts,
  also one inside a function. The graph's nodes are modules; a package is its ``__init__``:
  - ``import a.b.c`` imports ``a.b.c``;
  - ``from X import name`` (absolute or relative) imports ``X`` (a package: its ``__init__``) and, where
    ``X.name`` is a submodule, also ``X.name``. So a submodule that writes ``from . import sibling`` depends on
    its package's ``__init__``; it should write ``from .sibling import f`` instead.
* Few long functions: at most ``MAX_LONG_FUNCTIONS`` functions or methods over ``MAX_FUNCTION_LINES`` lines
  (from ``def`` to the end of the body, decorators not counted).
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("jaxdem", "surrogate", "inference")
MAX_FUNCTION_LINES = 80
MAX_LONG_FUNCTIONS = 3


def module_files() -> dict[str, Path]:
    """The modules of ``PACKAGES``.

    Returns
    -------
    dict
        Dotted module name (a package's ``__init__.py`` under the package's name) -> its file.
    """
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    """Absolute name of the module a ``from`` import reads from.

    Parameters
    ----------
    module : str
        The importing module.
    is_package : bool
        Whether ``module`` is a package's ``__init__`` (its relative imports start at itself).
    level : int
        Number of leading dots (0: absolute).
    target : str or None
        The dotted name after the dots (None for ``from . import x``).

    Returns
    -------
    str
        The absolute dotted name.
    """
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules one module imports (anywhere in its file).

    Parameters
    ----------
    module : str
        Its dotted name.
    path : Path
        Its file.
    modules : dict
        All project modules (:func:`module_files`).

    Returns
    -------
    set of str
        The imported project modules, itself left out.
    """
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(module, is_package, node.level, node.module)
            found.add(source)
            found.update(f"{source}.{alias.name}" for alias in node.names)
    return {name for name in found if name in modules and name != module}


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports.

    Returns
    -------
    dict
        The import graph of ``PACKAGES``.
    """
    modules = module_files()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle through each strongly connected component of more than one module (Tarjan).

    Parameters
    ----------
    graph : dict
        Module -> imported modules.

    Returns
    -------
    list of list of str
        Each circle as the modules along it, the first repeated at the end.
    """
    index, low, on_stack, stack, components = {}, {}, set(), [], []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(set(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return [_cycle_in(graph, component) for component in components]


def _cycle_in(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest circle through the alphabetically first module of a strongly connected component.

    Parameters
    ----------
    graph : dict
        Module -> imported modules.
    component : set of str
        The component's modules.

    Returns
    -------
    list of str
        The modules along the circle, the first repeated at the end.
    """
    start = min(component)
    previous, frontier = {start: None}, [start]
    while frontier:
        following = []
        for node in frontier:
            for nxt in sorted(graph[node] & component):
                if nxt == start:
                    path = [node]
                    while previous[path[-1]] is not None:
                        path.append(previous[path[-1]])
                    return path[::-1] + [start]
                if nxt not in previous:
                    previous[nxt] = node
                    following.append(nxt)
        frontier = following
    raise AssertionError(f"no circle in component {sorted(component)}")


def long_functions(limit: int = MAX_FUNCTION_LINES) -> list[tuple[int, str]]:
    """Functions and methods of ``PACKAGES`` longer than ``limit`` lines.

    Parameters
    ----------
    limit : int
        Longest allowed length, from ``def`` to the end of the body.

    Returns
    -------
    list of (int, str)
        (length, ``path:line name``), longest first.
    """
    found = []
    for name, path in module_files().items():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > limit:
                    found.append((length, f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"))
    return sorted(found, reverse=True)


def test_cycle_finder_sees_a_package_circle():
    graph = {"p": {"p.a"}, "p.a": {"p", "p.b"}, "p.b": set(), "q": {"p.b"}}
    assert find_cycles(graph) == [["p", "p.a", "p"]]
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_import_rules(tmp_path):
    modules = {"p": tmp_path / "__init__.py", "p.a": tmp_path / "a.py", "p.b": tmp_path / "b.py"}
    modules["p.a"].write_text("def f():\n    from . import b\n")
    assert imports_of("p.a", modules["p.a"], modules) == {"p", "p.b"}
    modules["p.a"].write_text("from .b import g\nimport p.b as pb\n")
    assert imports_of("p.a", modules["p.a"], modules) == {"p.b"}
    modules["p"].write_text("from .a import f\nfrom . import b\n")
    assert imports_of("p", modules["p"], modules) == {"p.a", "p.b"}


def test_no_import_circles():
    cycles = find_cycles(import_graph())
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_few_long_functions():
    found = long_functions()
    print("\n".join(f"{n:4d} lines  {where}" for n, where in found))
    assert len(found) <= MAX_LONG_FUNCTIONS, (
        f"{len(found)} functions over {MAX_FUNCTION_LINES} lines (at most {MAX_LONG_FUNCTIONS}):\n"
        + "\n".join(f"{n:4d} lines  {where}" for n, where in found))
