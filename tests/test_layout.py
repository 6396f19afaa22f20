"""The package's shape: no import cycles between its modules, no module over 400 lines.

Read with ``ast`` only (no module is imported, so no JAX): every ``import`` and ``from ...
import`` at any depth counts, module level and inside functions alike, and ``from
dhal_jax.x import y`` is an import of ``dhal_jax.x.y`` when ``y`` is a submodule.
"""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "dhal_jax"
MAX_LINES = 400


def module_files() -> dict:
    """``{"dhal_jax.x.y": path}`` of every module in the package (a package is its __init__)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(module: str, level: int, name: str, is_package: bool) -> str:
    """The absolute name of a relative import ``from .module import`` in module ``name``."""
    if level == 0:
        return module
    base = name.split(".")
    base = base[: len(base) - level + (1 if is_package else 0)]
    return ".".join(base + ([module] if module else []))


def imports_of(name: str, path: Path, modules: dict) -> set:
    """Package modules that ``name`` imports, wherever in the file the import statement is."""
    found = set()

    def add(target: str):
        # `import dhal_jax.a.b` also runs dhal_jax.a; the graph keeps the deepest module named
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node.module or "", node.level, name, path.name == "__init__.py")
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                add(sub if sub in modules else base)
    return found


def import_graph() -> dict:
    modules = module_files()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def find_cycle(graph: dict):
    """One import cycle as ``[a, b, ..., a]``, or None (iterative depth-first search)."""
    state = {}                  # 1: on the current path, 2: done
    for root in sorted(graph):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, ()))))
    return None


def test_the_graph_sees_function_level_and_submodule_imports():
    graph = import_graph()
    assert "dhal_jax.config" in graph["dhal_jax.io.checkpoints"]
    assert "dhal_jax.profiling" in graph["dhal_jax.bench"]           # inside a function
    assert "dhal_jax.learner" in graph["dhal_jax.rollout"]           # from dhal_jax import learner
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_bench_and_profiling_stay_out_of_the_core():
    """Only the bench CLI (and profiling itself) reach the benchmark and profiler code."""
    graph = import_graph()
    users = {m for m, deps in graph.items() if deps & {"dhal_jax.bench", "dhal_jax.profiling"}}
    assert users <= {"dhal_jax.bench"}, sorted(users)


def test_no_module_over_400_lines():
    long = {name: n for name, path in module_files().items()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: " + ", ".join(f"{k} ({v})" for k, v in sorted(long.items()))
