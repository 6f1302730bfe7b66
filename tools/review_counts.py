"""The code review's counts, measured on the source (``python -m sdins.tools.review_counts``): modules
over 400 lines, functions over 80, ``print`` in library modules (outside ``tools/``), import cycles
(every import, lazy ones included, read with ``ast``), ``Any`` in public signatures of the library, and
the ``duplicates`` pairs in product code (when that command is on the PATH).

Product code is the package's folders (``protocol``, ``filter_service``, ``emulator``, ``tools``); the
library is the first three. A module's length counts every line; a function's, its ``def`` to its end.
"""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("protocol", "filter_service", "emulator", "tools")
LIBRARY = ("protocol", "filter_service", "emulator")
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80


def modules(root: Path = ROOT) -> dict[str, Path]:
    """``sdins.x.y`` -> its file, for every module of the package's folders."""
    out = {}
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(["sdins", *parts])] = path
    return out


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The package's modules that module ``name`` imports (``from a import b``: ``a``, and ``a.b`` when
    that is a module)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return {m for m in found if m in known and m != name}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _library(path: Path, root: Path) -> bool:
    return path.relative_to(root).parts[0] in LIBRARY


def _public_any(tree: ast.Module) -> list[str]:
    """Public functions and methods (no leading underscore, in a public class) whose annotations say Any."""
    out: list[str] = []

    def annotated_any(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
        notes = [a.annotation for a in (*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs) if a.annotation]
        notes += [a.annotation for a in (fn.args.vararg, fn.args.kwarg) if a is not None and a.annotation]
        if fn.returns is not None:
            notes.append(fn.returns)
        return any(isinstance(n, ast.Name) and n.id == "Any" for note in notes for n in ast.walk(note))

    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and not node.name.startswith("_"):
            if annotated_any(node):
                out.append(node.name)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                public = not item.name.startswith("_") if isinstance(item, ast.FunctionDef) else False
                if public and isinstance(item, ast.FunctionDef) and annotated_any(item):
                    out.append(f"{node.name}.{item.name}")
    return out


def measure(root: Path = ROOT, with_duplicates: bool = True) -> dict[str, Any]:
    """Every count, with what makes it (module names, function names with their lengths)."""
    known = modules(root)
    long_modules: dict[str, int] = {}
    long_functions: dict[str, int] = {}
    prints: list[str] = []
    public_any: list[str] = []
    graph: dict[str, set[str]] = {}
    for name, path in known.items():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        rel = str(path.relative_to(root))
        if (n := len(text.splitlines())) > MAX_MODULE_LINES:
            long_modules[rel] = n
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno is not None:
                if (n := node.end_lineno - node.lineno + 1) > MAX_FUNCTION_LINES:
                    long_functions[f"{rel}:{node.name}"] = n
            if (
                _library(path, root)
                and isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "print"
            ):
                prints.append(f"{rel}:{node.lineno}")
        if _library(path, root):
            public_any += [f"{rel}:{f}" for f in _public_any(tree)]
        graph[name] = imports(name, path, known)
    out: dict[str, Any] = {
        "modules_over_400_lines": long_modules,
        "functions_over_80_lines": long_functions,
        "prints_in_library_modules": prints,
        "import_cycles": cycles(graph),
        "any_in_public_signatures": public_any,
    }
    if with_duplicates and shutil.which("duplicates"):
        done = subprocess.run(
            ["duplicates", "--most", "200", "--seconds", "120"], cwd=root, capture_output=True, text=True, check=False
        )
        rows = [line.split()[1:4] for line in done.stdout.splitlines() if line.startswith("D")]
        product = [r for r in rows if not r[0].startswith("tests/") and not r[2].startswith("tests/")]
        out["duplicate_pairs_in_product_code"] = len(product)
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    counts = measure(with_duplicates="--no-duplicates" not in args)
    if "--json" in args:
        print(json.dumps(counts, indent=2))
        return 0
    for key, value in counts.items():
        n = value if isinstance(value, int) else len(value)
        detail = "" if isinstance(value, int) or not value else f": {value}"
        print(f"{key.replace('_', ' ')}: {n}{detail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
