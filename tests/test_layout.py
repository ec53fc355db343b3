"""The package's shape: every module imports, no import cycle (between modules, nor between
sub-packages), no file over 400 lines. The import graph is read from the source with ast, function-
level imports included: an import deferred into a function to dodge a cycle is still a cycle."""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "emodiffusion"
MAX_LINES = 400


def module_files() -> dict[str, Path]:
    mods = {}
    for f in sorted(PACKAGE.rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = f
    return mods


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the package modules it imports (``from a import b`` counts a.b when that is a module)."""
    graph = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    deps.add(sub if sub in mods else node.module)
            elif isinstance(node, ast.Import):
                deps.update(alias.name for alias in node.names)
        graph[name] = {d for d in deps if d in mods and d != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as a list of nodes (first == last), or None."""
    state, stack = {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == "open":
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = "done"
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def subpackage(module: str) -> str:
    """emodiffusion.models.vae -> emodiffusion.models; a top-level module is its own node."""
    return ".".join(module.split(".")[:2])


def subpackage_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for a, deps in graph.items():
        out.setdefault(subpackage(a), set()).update(subpackage(b) for b in deps if subpackage(b) != subpackage(a))
    return out


def test_cycle_finder_finds_a_planted_cycle_and_passes_a_dag():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    sub = subpackage_graph({"emodiffusion.audio.x": {"emodiffusion.models.y"},
                            "emodiffusion.models.y": {"emodiffusion.audio.z"}, "emodiffusion.audio.z": set()})
    assert find_cycle(sub) == ["emodiffusion.audio", "emodiffusion.models", "emodiffusion.audio"]


def test_no_import_cycle_between_modules():
    cycle = find_cycle(import_graph(module_files()))
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_import_cycle_between_subpackages():
    graph = import_graph(module_files())
    cycle = find_cycle(subpackage_graph(graph))
    if cycle:
        links = [f"{a} -> {b} via " + ", ".join(sorted(f"{m} -> {d}" for m, ds in graph.items() for d in ds
                                                        if subpackage(m) == a and subpackage(d) == b))
                 for a, b in zip(cycle, cycle[1:])]
        pytest.fail("sub-package cycle:\n  " + "\n  ".join(links))


@pytest.mark.parametrize("name", sorted(m for m in module_files() if not m.endswith("__main__")))
def test_every_module_imports(name):
    importlib.import_module(name)


def test_no_file_over_400_lines():
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "tests").rglob("*.py"), *(ROOT / "benchmarks").rglob("*.py"),
             *(ROOT / "tools").rglob("*.py"), *(ROOT / "web").glob("*.mjs"),
             *(f for f in (PACKAGE / "serve" / "static").glob("*") if f.suffix in (".js", ".html", ".css"))]
    long = {str(f.relative_to(ROOT)): n for f in files if (n := len(f.read_text().splitlines())) > MAX_LINES}
    assert not long, f"files over {MAX_LINES} lines: {long}"
