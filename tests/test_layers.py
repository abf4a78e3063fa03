"""The package's layers: every import inside ``src/slc`` (function-local ones included) goes to a
lower or equal layer, and no module imports itself through others. A reader then follows a light
sample from the command line down to a pixel without going back and forth."""
import ast
import os

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")

#: Lowest first; a module may import modules of its own layer or below. A prefix ending in "."
#: stands for every module of that package.
LAYERS = [
    ("slc.errors", "slc.backend", "slc.values", "slc.memory", "slc.metrics", "slc.draws"),
    ("slc.fileio", "slc.plots", "slc.oidn", "slc.export.", "slc.scenes", "slc.scenes.", "slc.ranges", "slc.reservoir"),
    ("slc.lights",),
    ("slc.light_bounds",),
    ("slc.sphere_tree", "slc.hierarchical_rr"),
    ("slc.samplers", "slc.samplers."),
    ("slc.render",),
    ("slc.integrators", "slc.integrators.", "slc.checkpoint"),
    ("slc.cluster",),
    ("slc.session", "slc.vpl", "slc.vpl."),
    ("slc.experiments",),
    ("slc.commands", "slc.commands."),
    ("slc.cli", "slc", "slc.export"),
]


def layer(module):
    for rank, names in enumerate(LAYERS):
        if module in names or any(n.endswith(".") and module.startswith(n) for n in names):
            return rank
    raise AssertionError(f"{module} is in no layer of tests/test_layers.py: add it where it belongs")


def modules():
    out = {}
    for d, _, files in os.walk(os.path.join(SRC, "slc")):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(d, f)
                name = os.path.relpath(path, SRC)[:-3].replace(os.sep, ".")
                out[name[:-len(".__init__")] if name.endswith(".__init__") else name] = path
    return out


def imports(mods):
    """module -> the slc modules it imports anywhere in its file."""
    graph = {}
    for name, path in mods.items():
        package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
        found = set()
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names if a.name.split(".")[0] == "slc"}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                if base.split(".")[0] == "slc":
                    found |= {f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names}
        graph[name] = {m for m in found if m in mods and m != name}
    return graph


def test_every_import_goes_down():
    graph = imports(modules())
    up = [f"{a} (layer {layer(a)}) imports {b} (layer {layer(b)})" for a, bs in graph.items() for b in bs
          if layer(b) > layer(a)]
    assert not up, "upward imports:\n" + "\n".join(sorted(up))


def test_no_import_circle():
    graph = imports(modules())
    state, path = {}, []

    def visit(m):
        state[m] = "open"
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                raise AssertionError("import circle: " + " -> ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_function_local_import(tmp_path, monkeypatch):
    """Negative control: a lower module that imports an upper one inside a function is caught."""
    pkg = tmp_path / "slc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "render.py").write_text("def f():\n    from slc import session\n")
    (pkg / "session.py").write_text("from slc import render\n")
    monkeypatch.setattr(__import__(__name__), "SRC", str(tmp_path))
    graph = imports(modules())
    assert graph["slc.render"] == {"slc.session"} and graph["slc.session"] == {"slc.render"}
    try:
        test_no_import_circle()
    except AssertionError as e:
        assert "slc.render -> slc.session -> slc.render" in str(e)
    else:
        raise AssertionError("the circle was not found")
