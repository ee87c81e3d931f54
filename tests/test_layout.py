"""The package's layout: no module imports another that imports it back, lazily or not."""

import ast
from pathlib import Path

ROOT = Path(__file__).parent.parent / "src" / "matsm"


def imports() -> dict[str, set[str]]:
    """Module -> the matsm modules it imports anywhere in its body (type-checking blocks
    aside). ``from matsm.a import b`` counts as matsm.a.b when b is a module, else matsm.a."""
    files = {"matsm." + ".".join(f.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): f
             for f in ROOT.rglob("*.py")}
    graph = {}
    for mod, f in files.items():
        tree = ast.parse(f.read_text())
        skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                and getattr(node.test, "id", "") == "TYPE_CHECKING" for n in ast.walk(node)}
        deps = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("matsm"):
                subs = {f"{node.module}.{a.name}" for a in node.names} & files.keys()
                deps |= subs or {node.module}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("matsm")}
        graph[mod] = {d for d in deps if d in files and d != mod}
    return graph


def test_no_import_cycles():
    graph = imports()
    cycles = []

    def visit(mod, path):
        for dep in graph[mod]:
            if dep in path:
                cycles.append(path[path.index(dep):] + [dep])
            elif dep not in done:
                done.add(dep)
                visit(dep, path + [dep])

    for mod in sorted(graph):
        done = {mod}
        visit(mod, [mod])
    # a package's __init__ re-exporting its own modules is not a cycle between modules
    real = [c for c in cycles if not any(b.startswith(a + ".") for a, b in zip(c, c[1:]))]
    assert not real, "import cycles: " + "; ".join(" -> ".join(c) for c in real)


# The floors, lowest first: a module imports only from its own floor or below. The base modules
# (config, io, progress, compiles, folder) serve every floor; the envs know nothing of data,
# models or planning (an env and its exploration policy register with ``matsm.envs`` alone).
FLOORS = ("envs", "plot", "data", "models", "planning", "baselines", "experiments", "cli")


def floor(module: str) -> int:
    part = module.split(".")[1] if "." in module else ""
    return FLOORS.index(part) + 1 if part in FLOORS else 0


def test_no_module_imports_a_floor_above_its_own():
    up = sorted(f"{m} -> {d}" for m, deps in imports().items() for d in deps if floor(d) > floor(m))
    assert not up, "imports up a floor: " + "; ".join(up)
