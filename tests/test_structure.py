"""The package's shape, held: no function over ``MAX_LINES`` lines or ``MAX_PARAMS``
parameters without a ``# long: <reason>`` comment beside its ``def`` (measured by
tools/structure.py), and no module-level mutable state that a function changes — state
that lives across solves is an object the caller holds (``relaxfinger.methods.workspace.Workspace``).
"""

from __future__ import annotations

import ast
import importlib.util
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "relaxfinger"


def _load_structure():
    spec = importlib.util.spec_from_file_location("relaxfinger_structure", ROOT / "tools" / "structure.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


structure = _load_structure()


def _offenders(package: Path) -> list[str]:
    out = []
    for f in structure.functions(package):
        if f.reason or (f.lines <= structure.MAX_LINES and f.params <= structure.MAX_PARAMS):
            continue
        out.append(f"{f.module}.{f.name} (line {f.line}): {f.lines} lines, {f.params} parameters")
    return sorted(out)


# --------------------------------------------------------------------------- the measure itself


def _write(tmp_path: Path, source: str) -> Path:
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "mod.py").write_text(textwrap.dedent(source))
    return package


def _body(lines: int) -> str:
    """A function body of ``lines`` lines (the def line not counted)."""
    return "".join(f"    x{k} = {k}\n" for k in range(lines))


def test_the_measure_counts_lines_with_decorators_and_parameters_without_self(tmp_path):
    n = structure.MAX_LINES
    params = ", ".join(f"p{k}" for k in range(structure.MAX_PARAMS))
    source = (
        # exactly at the limits: allowed
        f"def at_limit({params}):\n" + _body(n - 1)
        # one line over, the extra line being a decorator
        + "@staticmethod\n" + "def one_line_over():\n" + _body(n - 1)
        # one parameter over
        + f"def one_param_over({params}, extra):\n    pass\n"
        # self is not a parameter
        + f"class C:\n    def method(self, {params}):\n        pass\n"
        # *args and **kwargs are
        + f"def star({params}, *args, **kwargs):\n    pass\n"
        # a reason on the line above, or on the def line, exempts
        + "# long: one equation written out\n" + "def excused_above():\n" + _body(n)
        + f"def excused_inline({params}, extra):  # long: the paper's argument list\n    pass\n"
    )
    package = _write(tmp_path, source)
    measured = {f.name: f for f in structure.functions(package)}
    assert (measured["at_limit"].lines, measured["at_limit"].params) == (n, structure.MAX_PARAMS)
    assert measured["one_line_over"].lines == n + 1
    assert measured["method"].params == structure.MAX_PARAMS
    assert measured["star"].params == structure.MAX_PARAMS + 2
    assert measured["excused_above"].reason and measured["excused_inline"].reason
    assert not measured["one_line_over"].reason
    assert [o.split(" ")[0] for o in _offenders(package)] == [
        "pkg.mod.one_line_over", "pkg.mod.one_param_over", "pkg.mod.star"]


# --------------------------------------------------------------------------- the package


def test_no_function_is_long_or_has_many_parameters_without_a_reason():
    offenders = _offenders(PACKAGE)
    assert not offenders, (
        f"over {structure.MAX_LINES} lines or {structure.MAX_PARAMS} parameters without a "
        f"'{structure.REASON} <reason>' comment beside the def:\n  " + "\n  ".join(offenders))


# --------------------------------------------------------------------------- module-level mutable state

#: Methods that change a list, dict or set in place.
MUTATORS = frozenset({"append", "extend", "insert", "pop", "popitem", "remove", "clear", "update",
                      "setdefault", "add", "discard", "sort", "reverse", "__setitem__", "__delitem__"})
#: Decorators that keep a cache for the life of the process.
CACHING_DECORATORS = frozenset({"cache", "lru_cache"})

_SCOPES = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)


def _module_names(tree: ast.Module) -> set[str]:
    """The names a module binds by assignment in its own scope (``if`` and ``try`` blocks included)."""
    return {n.id for n in _own_nodes(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}


def _own_nodes(func: ast.AST):
    """The nodes of ``func``'s own scope (not those of functions or classes nested in it)."""
    stack = list(ast.iter_child_nodes(func))
    while stack:
        node = stack.pop()
        yield node
        if not isinstance(node, _SCOPES):
            stack.extend(ast.iter_child_nodes(node))


def _locals(func: ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda, own: list[ast.AST]) -> set[str]:
    """The names local to ``func`` (``own``: the nodes of its own scope)."""
    a = func.args
    names = {p.arg for p in a.posonlyargs + a.args + a.kwonlyargs + [a.vararg, a.kwarg] if p is not None}
    for node in own:
        if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            names.add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(x.asname or x.name).split(".")[0] for x in node.names}
    declared_global = {n for node in own if isinstance(node, ast.Global) for n in node.names}
    return names - declared_global


def _mutations(own: list[ast.AST], module_names: set[str], shadowed: set[str]) -> list[tuple[str, int, str]]:
    """(name, line, how) for each change a function's own scope (its nodes ``own``) makes to
    a module-level name (``shadowed``: the names that are local there)."""
    visible = module_names - shadowed

    def target(node: ast.expr) -> str | None:
        return node.id if isinstance(node, ast.Name) and node.id in visible else None

    out = []
    for node in own:
        if isinstance(node, ast.Global):
            out += [(n, node.lineno, "global") for n in node.names]
        elif (isinstance(node, ast.Subscript) and isinstance(node.ctx, (ast.Store, ast.Del))
              and (name := target(node.value))):
            out.append((name, node.lineno, "item assignment" if isinstance(node.ctx, ast.Store) else "del"))
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and (name := target(node.value)):
            out.append((name, node.lineno, f".{node.attr} ="))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr in MUTATORS and (name := target(node.func.value))):
            out.append((name, node.lineno, f".{node.func.attr}()"))
    return out


def _decorator_name(node: ast.expr) -> str:
    node = node.func if isinstance(node, ast.Call) else node
    return node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else ""


def module_state(source: str) -> list[str]:
    """Where the functions of a module change module-level names, or cache across calls:
    one line per name (or cached function), naming the functions and lines."""
    tree = ast.parse(source)
    names = _module_names(tree)
    found: dict[str, list[str]] = {}

    def visit(node, shadowed: set[str]):
        for child in ast.iter_child_nodes(node):
            if not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, shadowed)
                continue
            where = getattr(child, "name", "<lambda>")
            for d in getattr(child, "decorator_list", []):
                if _decorator_name(d) in CACHING_DECORATORS:
                    found.setdefault(where, []).append(f"@{_decorator_name(d)} (line {d.lineno})")
            own = list(_own_nodes(child))
            inside = shadowed | _locals(child, own)
            for name, line, how in _mutations(own, names, inside):
                found.setdefault(name, []).append(f"{how} in {where} (line {line})")
            visit(child, inside)

    visit(tree, set())
    return [f"{name}: {', '.join(sorted(hows, key=lambda h: int(h.rsplit(' ', 1)[1][:-1])))}"
            for name, hows in found.items()]


def test_the_state_scan_finds_caches_and_ignores_locals():
    source = """
        import functools
        _CACHE = {}
        _SEEN = []
        _COUNT = 0
        TABLE = {"a": 1}
        CONSTANT = (1, 2)

        def cached(key):
            if key not in _CACHE:
                _CACHE[key] = key * 2
            return _CACHE[key]

        def remember(x):
            _SEEN.append(x)

        def count():
            global _COUNT
            _COUNT += 1

        @functools.lru_cache(maxsize=None)
        def memo(x):
            return x

        def reads_only():
            return TABLE["a"] + CONSTANT[0]

        def shadows(TABLE):
            TABLE["b"] = 2
            _SEEN = []
            _SEEN.append(1)
            def inner():
                _SEEN.clear()
            return inner
    """
    found = module_state(textwrap.dedent(source))
    assert [f.split(":")[0] for f in found] == ["_CACHE", "_SEEN", "_COUNT", "memo"], found


def test_no_module_level_mutable_state():
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        hits = module_state(path.read_text())
        if hits:
            found[str(path.relative_to(ROOT))] = hits
    assert not found, (
        "module-level state changed by functions (state that lives across solves belongs in an "
        "object the caller holds, e.g. relaxfinger.methods.workspace.Workspace):\n  "
        + "\n  ".join(f"{path}: {hit}" for path, hits in found.items() for hit in hits))
