"""The package's layers: no import circle between cpgjax's modules, and no import that runs back up (the engine
knows nothing of the trainer, the trainer nothing of the robot or the command line, the robot nothing of the
command line). Every import counts, at module level or inside a function."""
import ast
import os

ROOT = os.path.join(os.path.dirname(__file__), "..", "cpgjax")

#: the layers from the bottom, one subpackage each; a module may import from its own layer and those below
LAYERS = ["util", "sim", "cpg", "learn", "robot", "tasks", "live", "cli"]


def _modules():
    mods = {}
    for d, _, fs in os.walk(ROOT):
        for f in fs:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(d, f), os.path.join(ROOT, ".."))[:-3].replace(os.sep, ".")
                mods[rel[:-9] if rel.endswith(".__init__") else rel] = os.path.join(d, f)
    return mods


def _edges(mods):
    edges = {m: set() for m in mods}
    for m, path in mods.items():
        pkg = m.split(".") if path.endswith("__init__.py") else m.split(".")[:-1]
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.ImportFrom):
                base = pkg[:len(pkg) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            edges[m] |= {t for t in targets if t in mods and t not in (m, "cpgjax")}
    return edges


def _layer(mod):
    parts = mod.split(".")
    assert len(parts) >= 3 or (len(parts) == 2 and parts[1] in LAYERS), f"{mod}: outside every layer's subpackage"
    assert parts[1] in LAYERS, f"{mod}: in no layer; add its subpackage to LAYERS"
    return LAYERS.index(parts[1])


def _cycles(edges):
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    assert _cycles(_edges(_modules())) == []


def test_no_import_runs_back_up_the_layers():
    mods = _modules()
    up = [f"{m} -> {t}" for m, ts in _edges(mods).items() if m != "cpgjax" for t in ts if _layer(t) > _layer(m)]
    assert up == [], up


def test_the_checks_see_a_circle_and_an_upward_import():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c"]]
    assert _layer("cpgjax.sim.engine") < _layer("cpgjax.learn.train") < _layer("cpgjax.tasks.walking") < _layer("cpgjax.cli.main")


def test_every_module_sits_in_a_layer_subpackage():
    """The folders show the layers: only ``__init__`` sits at the top of the package, and every subpackage is a
    layer."""
    top = [f for f in os.listdir(ROOT) if f.endswith(".py") and f != "__init__.py"]
    assert top == [], top
    assert sorted(d for d in os.listdir(ROOT) if os.path.isfile(os.path.join(ROOT, d, "__init__.py"))) == sorted(LAYERS)
