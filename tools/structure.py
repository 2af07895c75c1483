"""The shape of the package, measured: modules per layer, the longest functions, the
functions with the most parameters, and the share of annotated signatures.

    python tools/structure.py [PACKAGE_DIR]      (default: relaxfinger/ beside this folder)

Long functions and long parameter lists are allowed where a comment beside the ``def``
says why (``# long: ...``); tests/test_structure.py holds the package to
:data:`MAX_LINES` and :data:`MAX_PARAMS` otherwise.
"""

from __future__ import annotations

import ast
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

#: A function longer than this (lines, decorators and docstring included) needs a reason beside it.
MAX_LINES = 80
#: A function with more parameters than this (``self`` and ``cls`` not counted) needs a reason beside it.
MAX_PARAMS = 8
#: The comment that gives the reason, on the ``def`` line or the line above it.
REASON = "# long:"


@dataclass(frozen=True)
class Function:
    """One function or method of the package."""

    module: str
    name: str
    line: int
    lines: int
    params: int
    annotated: int
    annotatable: int
    reason: bool


def _params(node: ast.FunctionDef | ast.AsyncFunctionDef) -> list[ast.arg]:
    a = node.args
    args = a.posonlyargs + a.args + a.kwonlyargs + [x for x in (a.vararg, a.kwarg) if x is not None]
    return [p for p in args if p.arg not in ("self", "cls")]


def functions(package: Path) -> list[Function]:
    """Every function of the modules under ``package``, nested ones included."""
    out = []
    for path in sorted(package.rglob("*.py")):
        source = path.read_text()
        lines = source.splitlines()
        module = ".".join(path.relative_to(package.parent).with_suffix("").parts)
        for node in ast.walk(ast.parse(source)):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            near = " ".join(lines[max(first - 2, 0):node.lineno])
            params = _params(node)
            annotated = sum(p.annotation is not None for p in params) + (node.returns is not None)
            out.append(Function(module, node.name, node.lineno, node.end_lineno - first + 1, len(params),
                                annotated, len(params) + 1, REASON in near))
    return out


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 else "(top level)"


def main(argv: list[str]) -> int:
    """Print the measures for the package folder ``argv[0]`` (default: relaxfinger/)."""
    package = Path(argv[0]) if argv else Path(__file__).resolve().parents[1] / "relaxfinger"
    funcs = functions(package)
    modules = sorted({".".join(p.relative_to(package.parent).with_suffix("").parts) for p in package.rglob("*.py")})
    print(f"{len(modules)} modules:", ", ".join(f"{k} {v}" for k, v in sorted(Counter(map(_layer, modules)).items())))
    print(f"{len(funcs)} functions; annotated signature parts "
          f"{sum(f.annotated for f in funcs)}/{sum(f.annotatable for f in funcs)} = "
          f"{sum(f.annotated for f in funcs) / sum(f.annotatable for f in funcs):.0%}; fully annotated functions "
          f"{sum(f.annotated == f.annotatable for f in funcs) / len(funcs):.0%}")
    print(f"\nlongest functions (over {MAX_LINES} lines: {sum(f.lines > MAX_LINES for f in funcs)}):")
    for f in sorted(funcs, key=lambda f: -f.lines)[:8]:
        print(f"  {f.lines:4d} lines  {f.module}.{f.name}" + ("  (reason given)" if f.reason else ""))
    print(f"\nmost parameters (over {MAX_PARAMS}: {sum(f.params > MAX_PARAMS for f in funcs)}):")
    for f in sorted(funcs, key=lambda f: -f.params)[:8]:
        print(f"  {f.params:4d} params {f.module}.{f.name}" + ("  (reason given)" if f.reason else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
