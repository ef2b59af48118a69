"""The package's import graph: layers point down, no cycles, not even inside functions.

The graph is read from the source (every ``import`` and ``from ... import`` anywhere in a
module, including inside functions and ``TYPE_CHECKING`` blocks), so a lazy import that
closes a circle fails here even though Python would run it.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "omnilpv"

#: Lower layers first; a module may import its own layer (acyclically) and any layer below.
LAYERS = {
    "omnilpv._version": 0,
    "omnilpv.errors": 0,
    "omnilpv.extras": 0,
    "omnilpv.validate": 1,
    "omnilpv.schema": 1,
    "omnilpv.io": 1,
    "omnilpv.outputs": 1,
    "omnilpv.lpv": 2,
    "omnilpv.robot": 3,
    "omnilpv.control": 4,
    "omnilpv.estimation": 4,
    "omnilpv.sim": 5,
    "omnilpv.plants": 6,
    "omnilpv.fault": 6,
    "omnilpv.studies": 7,
    "omnilpv.export": 8,
    "omnilpv.report": 8,
    "omnilpv.ros2": 8,
    "omnilpv.cli": 9,
    "omnilpv.__main__": 10,
    "omnilpv": 10,
}


def module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules(root: Path = PACKAGE) -> dict[str, Path]:
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Modules of the package that ``name`` imports, resolved to the most specific known module."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" for a in node.names] + [mod]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    mods = modules(root)
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


@functools.lru_cache(maxsize=1)
def package_graph() -> dict[str, set[str]]:
    """:func:`graph` of the package, read once per process (every parametrised test reads it)."""
    return graph()


def layer(name: str) -> int:
    """The layer of the most specific entry of :data:`LAYERS` above ``name``; the top-level ``omnilpv``
    entry is the package's own ``__init__`` only, so a new subpackage must be given its layer."""
    probe = name
    while probe not in LAYERS or (probe == "omnilpv" and name != "omnilpv"):
        probe = probe.rpartition(".")[0]
        if not probe:
            raise AssertionError(f"no layer assigned to {name!r}: add its subpackage to LAYERS")
    return LAYERS[probe]


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(g, WHITE)
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        colour[n] = GREY
        stack.append(n)
        for m in sorted(g.get(n, ())):
            if colour.get(m, BLACK) == GREY:
                return stack[stack.index(m) :] + [m]
            if colour.get(m) == WHITE and (c := visit(m)):
                return c
        stack.pop()
        colour[n] = BLACK
        return None

    for n in sorted(g):
        if colour[n] == WHITE and (c := visit(n)):
            return c
    return None


def test_the_graph_is_read_from_every_import_statement():
    g = package_graph()
    # known edges of each kind: top-level relative, package-relative, absolute
    assert "omnilpv.control.design" in g["omnilpv.sim.simulate"]
    assert "omnilpv.errors" in g["omnilpv.lpv.synthesis"]
    assert "omnilpv.cli.main" in g["omnilpv.cli"]


def test_cycle_finder_finds_a_planted_cycle_inside_a_function(tmp_path):
    pkg = tmp_path / "omnilpv"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub.b import x\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..a import y\n    return y\n")
    g = graph(pkg)
    assert g["omnilpv.a"] == {"omnilpv.sub.b"} and g["omnilpv.sub.b"] == {"omnilpv.a"}
    assert find_cycle(g) == ["omnilpv.a", "omnilpv.sub.b", "omnilpv.a"]
    (pkg / "sub" / "b.py").write_text("def f():\n    return 1\n")
    assert find_cycle(graph(pkg)) is None


def test_no_import_cycles():
    cycle = find_cycle(package_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


@pytest.mark.parametrize("name", sorted(modules()))
def test_imports_point_down(name):
    g = package_graph()
    up = [m for m in g[name] if layer(m) > layer(name)]
    assert not up, f"{name} (layer {layer(name)}) imports higher layers: {up}"


def test_the_generic_lpv_layer_knows_nothing_of_the_robot():
    g = package_graph()
    for name, deps in g.items():
        if name.startswith("omnilpv.lpv"):
            outside = {m for m in deps if not m.startswith("omnilpv.lpv")}
            assert outside <= {"omnilpv.errors", "omnilpv.validate"}, (name, outside)
    text = "\n".join(p.read_text() for p in (PACKAGE / "lpv").rglob("*.py")).lower()
    for word in ("robotparams", "omnilpv.robot", "from ..robot", "from ..control"):
        assert word not in text, f"omnilpv.lpv mentions {word!r}"


def test_every_public_name_resolves():
    """``omnilpv.__all__`` is the documented API: every name, the lazily loaded ones too, must exist
    (a lazy entry that names the wrong module would only fail when a user first touches it)."""
    import omnilpv

    missing = [name for name in omnilpv.__all__ if not hasattr(omnilpv, name)]
    assert not missing, f"omnilpv.__all__ names that do not resolve: {missing}"


def private_imports(root: Path = PACKAGE) -> list[tuple[str, str, str]]:
    """Every ``from X import _name`` of the package where ``X`` is another module: ``(importer, X, name)``.

    Dunder names (``__version__``) are public by convention; a module may import its own names.
    """
    mods = modules(root)
    found = []
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for alias in node.names:
                private = alias.name.startswith("_") and not (alias.name.startswith("__") and alias.name.endswith("__"))
                if private and source != name:
                    found.append((name, source, alias.name))
    return found


def test_the_private_import_finder_finds_a_planted_one(tmp_path):
    pkg = tmp_path / "omnilpv"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from ._version import __version__\n")
    (pkg / "_version.py").write_text("__version__ = '0'\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("_x = 1\ny = 2\n")
    (pkg / "sub" / "b.py").write_text("from .a import y\n\ndef f():\n    from ..sub.a import _x\n    return _x\n")
    assert private_imports(pkg) == [("omnilpv.sub.b", "omnilpv.sub.a", "_x")]
    (pkg / "sub" / "b.py").write_text("from .a import y\n")
    assert private_imports(pkg) == []


def test_no_module_imports_another_modules_private_name():
    found = [f"{m} takes {n} from {s}" for m, s, n in private_imports()]
    assert not found, f"{len(found)} private names imported across modules: " + "; ".join(found)
