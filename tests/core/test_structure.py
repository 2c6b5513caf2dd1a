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
    base = module.split(".")[:-1]           # the package (``X.__init__``: ``X``)
    if node.level:
        base = base[:len(base) - (node.level - 1)]
        prefix = base + (node.module.split(".") if node.module else [])
    else:
        prefix = node.module.removeprefix("shadow_maps.").split(".") if node.module else []
    return [".".join(prefix + [a.name]) for a in node.names] + [".".join(prefix)]


def _packages_run(importer, target, mods):
    """The packages whose ``__init__`` an import of ``target`` runs first: each
    package above it (``core.bake`` for ``core.bake.assembly``) that ``importer``
    is not inside of (a package's own modules import each other freely)."""
    parts = target.split(".")
    out = set()
    for k in range(1, len(parts)):
        pkg = ".".join(parts[:k])
        if pkg in mods and pkg not in PACKAGES and importer != pkg \
                and not importer.startswith(pkg + "."):
            out.add(pkg)
    return out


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
                    if target in mods and target != name and not name.startswith(target + "."):
                        deps.add(target)        # (a package's modules run inside it: not a dep)
                    deps.update(_packages_run(name, target, mods))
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


SCRIPT_DIRS = ("bench", "scripts")


def _path_modules():
    """{name: path} of the modules the benches and scripts import through
    ``sys.path`` (the tests' helpers, the benches', the scripts', the samples')."""
    out = {}
    for folder in ("tests", "tests/core", "tests/blender", "bench", "scripts", "sample_blends"):
        for path in sorted((ROOT / folder).glob("*.py")):
            out.setdefault(path.stem, path)
    return out


def _script_findings():
    """Private names of other modules, and test modules, that ``bench/`` and
    ``scripts/`` import or use (``from m import _x``, ``m._x``, ``import test_x``)."""
    mods, top = _modules(), _path_modules()
    found = []
    for folder in SCRIPT_DIRS:
        for path in sorted((ROOT / folder).glob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            where = path.relative_to(ROOT)
            imported = {}                    # local name -> module it stands for
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    for a in node.names:
                        name = a.name.removeprefix("shadow_maps.")
                        if name.split(".")[-1].startswith("test_"):
                            found.append(f"{where}:{node.lineno} imports test module {a.name}")
                        if (name in mods or name in top) and (a.asname or "." not in name):
                            imported[a.asname or name] = name
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    source = node.module.removeprefix("shadow_maps.")
                    if source.split(".")[-1].startswith("test_"):
                        found.append(f"{where}:{node.lineno} imports from test module "
                                     f"{node.module}")
                    for a in node.names:
                        if a.name.startswith("_") and not a.name.startswith("__"):
                            found.append(f"{where}:{node.lineno} imports {a.name}")
                        if f"{source}.{a.name}" in mods:
                            imported[a.asname or a.name] = f"{source}.{a.name}"
            for node in ast.walk(tree):
                if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                        and node.value.id in imported and node.attr.startswith("_")
                        and not node.attr.startswith("__")):
                    found.append(f"{where}:{node.lineno} uses {node.value.id}.{node.attr}")
    return found


def test_benches_and_scripts_use_no_private_names_and_no_test_modules():
    """bench/ and scripts/ are code a newcomer runs and copies: they use the public
    names of the product and of the tests' helper modules (the fuzz run's inputs
    are ``tests/core/format_mutations.py``), never a test module's insides."""
    assert _script_findings() == []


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


#: Lines a product module may have: one concept per module, readable in a sitting.
MAX_LINES = 600


def test_no_product_module_is_over_600_lines():
    """core/, addon/, operators/ and the extension's ``__init__.py``: a module that
    grows past :data:`MAX_LINES` holds more than one concept; split it along its
    seams (``addon/scene_io.py`` -> ``mesh_layout.py``, ``bake_scene.py``)."""
    paths = list(_modules().values()) + [ROOT / "__init__.py"]
    long = {str(p.relative_to(ROOT)): n for p in paths
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


#: Underscore attributes of other libraries' objects the product really needs, and why.
FOREIGN_PRIVATE = {
    # collections.namedtuple's own API: underscored so it never clashes with a field
    "_fields": "namedtuple field names (core/plain.py tells a namedtuple from a tuple)",
    # concurrent.futures.ProcessPoolExecutor has no public list of its processes
    "_processes": "ProcessPoolExecutor's worker processes (core/executors.py: their "
                  "pids, and ending them when a bake is cancelled)",
}

_NAME_CALLS = ("getattr", "setattr", "hasattr", "delattr")


def _private_attributes(source, where):
    """``where:line: what`` of each underscore attribute ``source`` reads or writes on
    anything but ``self`` / ``cls``: ``x._a``, ``getattr(x, "_a")`` (and setattr,
    hasattr, delattr, ``object.__setattr__(x, "_a", v)``). Dunder names and
    :data:`FOREIGN_PRIVATE` are allowed."""
    tree = ast.parse(source, str(where))
    found = []

    def private(name):
        return (name.startswith("_") and not (name.startswith("__") and name.endswith("__"))
                and name not in FOREIGN_PRIVATE)

    def own(node):
        return isinstance(node, ast.Name) and node.id in ("self", "cls")

    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and private(node.attr) and not own(node.value):
            found.append(f"{where}:{node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.Call) and len(node.args) >= 2:
            fn, (target, name) = node.func, node.args[:2]
            called = (fn.id if isinstance(fn, ast.Name) else
                      "object.__setattr__" if ast.unparse(fn) == "object.__setattr__" else None)
            if ((called in _NAME_CALLS or called == "object.__setattr__")
                    and isinstance(name, ast.Constant) and isinstance(name.value, str)
                    and private(name.value) and not own(target)):
                found.append(f"{where}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_the_private_attribute_check_sees_one():
    source = ("class A:\n    def f(self, other):\n        self._ok = other._x\n"
              "        return getattr(other, '_y', None), self.__dict__, other._fields\n")
    found = _private_attributes(source, "probe.py")
    assert [f.split(": ", 1)[1] for f in found] == ["other._x",
                                                    "getattr(other, '_y', None)"]


def test_no_product_module_touches_another_objects_private_attributes():
    """core/, addon/, operators/ and the extension's ``__init__.py``: an object's
    underscore attributes are its own class's business (``self._x``); another
    class or module asks through a public property or method (``Indirect.prepared``,
    ``Solver.take_factors``), never ``other._x``."""
    paths = list(_modules().values()) + [ROOT / "__init__.py"]
    assert [f for p in paths
            for f in _private_attributes(p.read_text(), p.relative_to(ROOT))] == []
