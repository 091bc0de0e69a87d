"""The house's rules, read from the code's own imports: packages form layers (no import cycle
between them), only the command line reaches the bridge, no private name crosses a module, and
the public API of ``tiltquad_px4`` resolves without loading the heavy modules."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO

PACKAGES = ("tiltquad_px4", "sitl_bridge")


def _modules() -> dict[str, Path]:
    out = {}
    for top in PACKAGES:
        for path in sorted((REPO / top).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> list[tuple[str, list[str]]]:
    """(module imported, names taken) for every import of a project module, lazy ones too."""
    found = []
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names if a.name.split(".")[0] in PACKAGES]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] in PACKAGES:
                names = [a.name for a in node.names]
                subs = [n for n in names if f"{target}.{n}" in known]
                found += [(f"{target}.{s}", []) for s in subs]
                found.append((target, [n for n in names if n not in subs]))
    return found


def _box(module: str) -> str:
    """The layer a module belongs to: ``sitl_bridge``, or tiltquad_px4's sub-package/module."""
    parts = module.split(".")
    return parts[0] if parts[0] == "sitl_bridge" or len(parts) == 1 else ".".join(parts[:2])


def _box_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {_box(m): set() for m in mods}
    for name, path in mods.items():
        for target, _ in _imports(name, path, set(mods)):
            if _box(target) != _box(name) and _box(target) != "tiltquad_px4":
                graph[_box(name)].add(_box(target))
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_packages_form_layers_without_cycles():
    graph = _box_graph()
    assert "tiltquad_px4.model" in graph and "sitl_bridge" in graph
    assert _cycle(graph) is None, f"import cycle between packages: {' -> '.join(_cycle(graph))}"


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_only_the_command_line_imports_the_bridge():
    graph = _box_graph()
    users = sorted(b for b, deps in graph.items() if "sitl_bridge" in deps)
    assert users == ["tiltquad_px4.cli"]
    cli_users = sorted(b for b, deps in graph.items() if "tiltquad_px4.cli" in deps)
    assert cli_users == ["tiltquad_px4.__main__"]


def test_no_private_name_is_imported_across_modules():
    mods = _modules()
    benches = {f"benchmarks.{p.stem}": p for p in (REPO / "benchmarks").glob("*.py")}
    bad = []
    for name, path in {**mods, **benches}.items():
        for target, names in _imports(name, path, set(mods)):
            bad += [f"{name} takes {target}.{n}" for n in names
                    if n.startswith("_") and not n.startswith("__")]
    assert not bad, "\n".join(bad)


def test_public_api_resolves_lazily():
    code = ("import sys, tiltquad_px4 as tq\n"
            "assert 'numba' not in sys.modules and 'numpy' not in sys.modules\n"
            "missing = [n for n in tq.__all__ if getattr(tq, n, None) is None]\n"
            "assert not missing, missing\n"
            "v = tq.load_vehicle('aliv3')\n"
            "assert tq.linearize(v).Bv.shape[0] == 6\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def _public_definitions(tree: ast.Module) -> set[str]:
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
    return {n for n in names if not n.startswith("_")}


def _declared_all(tree: ast.Module) -> list[str] | None:
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, ast.AnnAssign) else []
        if any(getattr(t, "id", None) == "__all__" for t in targets) and node.value is not None:
            try:
                return list(ast.literal_eval(node.value))
            except ValueError:      # built at import (the package's lazy public API)
                return []
    return None


def test_every_module_declares_its_interface():
    """Each module that defines public functions or classes lists them in ``__all__``, and
    every name in an ``__all__`` exists in its module."""
    missing, unknown = [], []
    for name, path in _modules().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        declared = _declared_all(tree)
        defined = _public_definitions(tree)
        if declared is None:
            if defined and not name.endswith("__main__"):
                missing.append(name)
            continue
        bound = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | defined | {
            a.asname or a.name.split(".")[0] for n in ast.walk(tree)
            if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
        unknown += [f"{name}.{n}" for n in declared if n not in bound]
    assert not missing, f"modules without __all__: {missing}"
    assert not unknown, f"__all__ names that the module does not define: {unknown}"
