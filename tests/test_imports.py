"""The package's import structure: every module imports on its own, with no cycle, and the data
flows one way (the frontend never imports the backend; the pure core never imports the edges)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("eyesky", "factors")


def _modules() -> list[str]:
    out = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out.append(".".join(parts))
    return out


def _imports(module: str, top_level_only: bool) -> set[str]:
    """The project modules ``module`` imports (``top_level_only``: at import time, i.e. not
    inside functions nor under ``if TYPE_CHECKING``)."""
    rel = Path(*module.split("."))
    path = ROOT / rel / "__init__.py" if (ROOT / rel).is_dir() else ROOT / rel.with_suffix(".py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[str] = set()

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                if not top_level_only:
                    visit(child, True)
                continue
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                found.add(child.module)
                found.update(f"{child.module}.{a.name}" for a in child.names)
            elif isinstance(child, ast.Import):
                found.update(a.name for a in child.names)
            visit(child, in_function)

    visit(tree, False)
    known = set(_modules())
    return {m for m in found if m in known and m != module}


def test_every_module_imports_on_its_own():
    # One interpreter, the project's modules dropped from sys.modules before each import:
    # a module that only imports when another was imported first fails here.
    code = (
        "import importlib, sys\n"
        f"mods = {_modules()!r}\n"
        "bad = []\n"
        "for m in mods:\n"
        "    for k in [k for k in sys.modules if k.split('.')[0] in ('eyesky', 'factors')]:\n"
        "        del sys.modules[k]\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except Exception as e:\n"
        "        bad.append(f'{m}: {type(e).__name__}: {e}')\n"
        "print('\\n'.join(bad))\n"
        "sys.exit(1 if bad else 0)\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_no_import_cycle():
    graph = {m: _imports(m, top_level_only=True) for m in _modules()}
    state: dict[str, int] = {}
    path: list[str] = []

    def dfs(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return path[path.index(n) :] + [n]
            if n not in state and (cycle := dfs(n)):
                return cycle
        path.pop()
        state[m] = 2
        return None

    for m in graph:
        if m not in state:
            cycle = dfs(m)
            assert cycle is None, " -> ".join(cycle)


def test_the_data_flows_one_way():
    # Anywhere in the module, lazy imports included.
    rules = {
        "eyesky.frontend": ("eyesky.backend", "eyesky.pipeline", "eyesky.tracking"),
        "eyesky.io": ("eyesky.frontend", "eyesky.backend", "eyesky.tracking", "eyesky.pipeline"),
        "eyesky.records": ("eyesky.",),
        "factors": ("eyesky.",),
    }
    # records may use the project's leaf helpers (no records, no stage): messages, errors.
    allowed = {"factors": ("eyesky.frames",), "eyesky.records": ("eyesky._validate",)}
    bad = []
    for m in _modules():
        for prefix, banned in rules.items():
            if m != prefix and not m.startswith(prefix + "."):
                continue
            for imp in _imports(m, top_level_only=False):
                if any(imp.startswith(b) for b in banned) and not imp.startswith(
                    allowed.get(prefix, ("\0",))
                ):
                    bad.append(f"{m} imports {imp}")
    assert not bad, "\n".join(bad)
