"""The package's layout: no module imports another that imports it back, lazily or not, nor one
above its floor; and the API the docs render documents every parameter."""

import ast
import re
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


def undocumented(tree: ast.Module) -> list[str]:
    """The public functions and methods (``__call__`` too) of a module whose Google docstring's
    Args do not name exactly their parameters, or that return a value and have no Returns."""
    found = []

    def own(fn):  # fn's nodes, not those of the functions it defines
        stack = [n for n in fn.body if not isinstance(n, ast.FunctionDef | ast.ClassDef)]
        while stack:
            n = stack.pop()
            yield n
            stack += [c for c in ast.iter_child_nodes(n)
                      if not isinstance(c, ast.FunctionDef | ast.Lambda | ast.ClassDef)]

    def check(fn, where):
        if {getattr(d, "id", None) for d in fn.decorator_list} & {"property", "cached_property", "overload"}:
            return
        a = fn.args
        params = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
        params = params[1:] if params[:1] in (["self"], ["cls"]) else params
        params += [f"*{a.vararg.arg}"] if a.vararg else []
        params += [f"**{a.kwarg.arg}"] if a.kwarg else []
        doc = ast.get_docstring(fn) or ""
        args = re.search(r"^Args:\n((?: {4}.*\n?|\n)*)", doc, re.M)
        named = re.findall(r"^ {4}(\*{0,2}\w+):", args.group(1), re.M) if args else []
        if not doc or sorted(named) != sorted(params):
            found.append(f"{where}{fn.name} (Args {named}, parameters {params})")
        elif any(isinstance(n, ast.Return) and n.value is not None and getattr(n.value, "value", 0) is not None
                 for n in own(fn)) and not re.search(r"^(Returns|Yields):", doc, re.M):
            found.append(f"{where}{fn.name} (no Returns)")

    def visit(body, where):
        for n in body:
            if isinstance(n, ast.ClassDef) and not n.name.startswith("_"):
                visit(n.body, f"{where}{n.name}.")
            elif isinstance(n, ast.FunctionDef) and (not n.name.startswith("_") or n.name == "__call__"):
                check(n, where)

    visit(tree.body, "")
    return found


def test_the_public_api_documents_its_parameters_and_returns():
    """The docs render every module but the command line (docs/api): its public functions name
    every parameter in Args, as the signature spells it (mkdocs --strict refuses a name the
    signature lacks, not one left out)."""
    missing = [f"{f.relative_to(ROOT)}: {what}" for f in sorted(ROOT.rglob("*.py")) if f.name != "cli.py"
               for what in undocumented(ast.parse(f.read_text()))]
    assert not missing, "undocumented:\n" + "\n".join(missing)
