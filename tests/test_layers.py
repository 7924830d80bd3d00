"""The house: core/ imports only downward, in no circle, with every import at the top.

Layers, lowest first (a module may import its own layer and the ones below):
    params, spaces  <  files  <  sim  <  perception  <  learning  <  experiments
core never imports app. An import inside a function is allowed only for an optional
heavy dependency (ray, playwright) or a drawing library used only to draw (matplotlib, cv2).
"""
import ast
import pathlib

CORE = pathlib.Path(__file__).resolve().parent.parent / "core"
LAYERS = {"params": 0, "spaces": 0, "files": 1, "sim": 2, "perception": 3, "learning": 4, "experiments": 5}
LAZY_OK = ("ray", "playwright", "matplotlib", "cv2")


def module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(CORE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: pathlib.Path):
    """(imported module, line, at top level?) for every import in the file."""
    tree = ast.parse(path.read_text())
    top = set(id(n) for n in tree.body)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}:{node.lineno}: relative import; core uses absolute imports")
            mod = node.module or ""
            for a in node.names:  # "from core.x import y" may name a submodule y
                out.append((f"{mod}.{a.name}" if f"{mod}.{a.name}" in ALL else mod, node.lineno, id(node) in top))
    return out


FILES = sorted(CORE.rglob("*.py"))
ALL = {module_name(p) for p in FILES}


def layer(mod: str) -> int | None:
    parts = mod.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def graph():
    g = {}
    for p in FILES:
        me = module_name(p)
        g[me] = {m for m, _, _ in imports_of(p) if m in ALL and m != "core"}
    return g


def test_no_import_of_app_and_no_late_import_of_core():
    bad = []
    for p in FILES:
        for mod, line, at_top in imports_of(p):
            if mod == "app" or mod.startswith("app."):
                bad.append(f"{p.name}:{line} imports {mod}")
            if not at_top and not mod.split(".")[0] in LAZY_OK:
                bad.append(f"{p.relative_to(CORE)}:{line}: import of {mod} inside a function")
    assert not bad, "\n".join(bad)


def test_imports_only_go_downward():
    bad = []
    for me, deps in graph().items():
        mine = layer(me)
        for d in deps:
            theirs = layer(d)
            if mine is not None and theirs is not None and theirs > mine:
                bad.append(f"{me} (layer {mine}) imports {d} (layer {theirs})")
    assert not bad, "\n".join(bad)


def test_no_import_circles():
    g = graph()
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = "open"
        for d in sorted(g.get(m, ())):
            if state.get(d) == "open":
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, stack + [d])
        state[m] = "done"

    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def test_every_core_module_sits_in_a_layer():
    loose = [m for m in ALL if m not in ("core",) and layer(m) is None]
    assert not loose, loose


def test_the_checker_sees_a_circle_and_an_upward_import(tmp_path, monkeypatch):
    """The checks above can fail: a made-up upward import and circle are found."""
    g = {"core.sim.a": {"core.learning.b"}, "core.learning.b": {"core.sim.a"}}
    monkeypatch.setattr(__import__(__name__), "graph", lambda: g)
    import pytest

    with pytest.raises(AssertionError, match="layer 2"):
        test_imports_only_go_downward()
    with pytest.raises(AssertionError, match="core.learning.b -> core.sim.a -> core.learning.b"):
        test_no_import_circles()


def test_no_module_over_400_lines():
    long = [f"{p.relative_to(CORE)}: {n}" for p in FILES if (n := len(p.read_text().splitlines())) > 400]
    assert not long, long
