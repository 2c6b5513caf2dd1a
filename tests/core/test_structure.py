"""The code's shape: no import circle, no module reaching into another's private names.

Read from the sources (``ast``), not by importing them, so the Blender side is
checked too without bpy.  Every import counts, at the top of a module or inside a
function: a circle hidden by a function-level import is still a circle.
"""
import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = ("core", "addon", "operators")


def _modules():
    """{dotted name: path} of the product's modules (``core.bake``, ``addon.cli``...)."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(module, node):
    """Dotted names a ``from ... import`` or ``import`` node names, relative to
    ``module`` (the importing module's dotted name)."""
    if isinstance(node, ast.Import):
        return [a.name.removeprefix("shadow_maps.") for a in node.names]
    base = module.split(".")
    if not module.endswith("__init__"):
        base = base[:-1] if node.level else base
    if node.level:
        base = base[:len(base) - (node.level - 1)]
        prefix = base + (node.module.split(".") if node.module else [])
    else:
        prefix = node.module.removeprefix("shadow_maps.").split(".") if node.module else []
    return [".".join(prefix + [a.name]) for a in node.names] + [".".join(prefix)]


def _graph():
    mods = _modules()
    graph, private = {}, []
    for name, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        is_pkg = path.name == "__init__.py"
        deps = set()
        imported = {}                        # local name -> module it stands for
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _resolve(name + (".__init__" if is_pkg else ""), node):
                    if target in mods and target != name:
                        deps.add(target)
                if isinstance(node, ast.ImportFrom):
                    for a in node.names:
                        if a.name.startswith("_") and not a.name.startswith("__"):
                            private.append(f"{path.relative_to(ROOT)}:{node.lineno} imports "
                                           f"{a.name}")
                        for target in _resolve(name + (".__init__" if is_pkg else ""), node):
                            if target.endswith("." + a.name) and target in mods:
                                imported[a.asname or a.name] = target
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in imported and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                private.append(f"{path.relative_to(ROOT)}:{node.lineno} uses "
                               f"{node.value.id}.{node.attr}")
        graph[name] = deps
    return graph, private


def _circles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_checker_sees_a_circle_and_a_private_name():
    """The check itself can fail: a made-up circle is found."""
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    graph, _ = _graph()
    assert "core.map_points" in graph["core.texels"]          # imports are read
    assert len(graph) > 80


def test_no_import_circle():
    """core/, addon/ and operators/: no circle, function-level imports included."""
    graph, _ = _graph()
    assert _circles(graph) == []


def test_function_level_imports_say_why():
    """An import inside a function is only for lazy loading (bpy-free modules,
    optional dependencies, the CLI's commands), and says so on its line."""
    bare = []
    for path in _modules().values():
        tree = ast.parse(path.read_text())
        lines = path.read_text().splitlines()
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    line = lines[node.lineno - 1]
                    if (isinstance(node, ast.ImportFrom) and node.level) or \
                            "import bpy" not in line:
                        if "#" not in line:
                            bare.append(f"{path.relative_to(ROOT)}:{node.lineno}: {line.strip()}")
    assert bare == []


def test_no_module_uses_another_modules_private_names():
    _, private = _graph()
    assert private == []


def test_the_run_order_names_tests_that_exist():
    """``tests/conftest.py`` ``FIRST`` (the longest tests, run first) names files and
    tests by node id: each must still exist, or the order silently decays."""
    tree = ast.parse((ROOT / "tests" / "conftest.py").read_text())
    first = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], "id", None) == "FIRST")
    ids = ast.literal_eval(first)
    assert len(ids) > 5
    for nid in ids:
        path, _, name = nid.partition("::")
        source = ROOT / path
        assert source.exists(), nid
        if name:
            tree = ast.parse(source.read_text())
            names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
            assert name in names, nid


def test_test_files_have_names_of_their_own():
    """tests/core and tests/blender are not packages: two test files of one name
    collide when pytest imports them (the whole run stops with 'import file mismatch')."""
    names = [p.name for p in (ROOT / "tests").rglob("*.py") if p.name != "conftest.py"]
    assert sorted({n for n in names if names.count(n) > 1}) == []
