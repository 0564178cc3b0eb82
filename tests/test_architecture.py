"""Static checks of prru_pin's architecture: the package is parsed with ``ast``, never imported.

The package folder is located with ``importlib.util.find_spec("prru_pin")`` (for a top-level name
this finds the package without executing it); every ``.py`` file below it is parsed, subpackages
included. The ``prru_pin.urdf`` data package lives in another folder (``urdf/``, mapped by
``package-dir``) and holds no code, so it is not checked. The test files are the ``.py`` files of
this file's folder.

Each check is a plain function over parsed sources that returns a list of violation strings (each
naming the file and line); the tests assert that list is empty, and the ``test_selfcheck_*`` tests
feed each checker a tiny synthetic source to prove it can fail.

Choices made here (the layers are the tier contract in pyproject.toml, ``[tool.prru_pin.layers]``):

* Module names are dotted and relative to ``prru_pin`` (``"kinematics"``,
  ``"calibration.identify"``; a subpackage's ``__init__`` has the subpackage's own name,
  ``"calibration"``). The package's own ``__init__`` is called ``ROOT`` and is exempt as an
  importer: it re-exports everything.
* Every import anywhere in a module counts: top level, inside functions (lazy imports), inside
  ``if TYPE_CHECKING:`` blocks, and ``importlib.import_module("prru_pin.x")`` with a literal name.
  TYPE_CHECKING imports are *not* exempt: a type-only import still says "this module knows about
  that one"; a lower layer that names a higher layer's type is coupled to it, and the fix (move
  the type down, or use a protocol) is the same as for a runtime import.
* ``from P import name`` (absolute or relative) depends on the submodule ``P.name`` when that is a
  module (found in the package, or listed in ``LAYERS`` as planned), else on ``P`` itself. So
  ``from . import name`` of a non-module, or ``import prru_pin``, depends on the package
  ``__init__``; from inside the package that is a violation (the ``__init__`` imports everything:
  a cycle), with one exception: ``from . import __version__`` (or ``from prru_pin import
  __version__``) is allowed when the package ``__init__`` itself *assigns* ``__version__`` (a leaf
  constant, read lazily by ``io`` for file headers); if ``__version__`` is ever re-exported from a
  submodule, import it from that submodule. A parent package's ``__init__`` that runs as a side
  effect of importing one of its submodules is not counted.
* Layers: an edge A -> B needs ``LAYERS[B] <= LAYERS[A]``; on equal layers the graph restricted to
  that layer must stay acyclic. A module missing from ``LAYERS`` fails; a ``LAYERS`` entry without
  a file is a planned module and is ignored, but at least ``MIN_EXISTING`` entries must exist.
* Private names: a name starting with ``_`` that is not a dunder (``__version__`` is public).
  Flagged: ``from .x import _name`` for any prru_pin module x other than ``_json``, and
  ``alias._name`` where ``alias`` is bound by an import of a prru_pin module (``from . import
  kinematics``, ``import prru_pin.kinematics as kin``, ``import prru_pin.kinematics`` then
  ``prru_pin.kinematics._f``). The alias check is name-based over the whole file: it ignores
  scopes and rebinding.
* Kind strings: comparisons (``==``, ``!=``, ``is``, ``is not``, ``in``, ``not in``; also literals
  inside tuple/list/set operands of ``in``) and ``match``/``case`` values with a kind literal.
  ``measures`` owns the measurement kinds (``"pose"``, ``"position"``, ``"point"``), ``closures``
  the closure dimensions (``"6d"``, ``"3d"``). ``x.shape[1]`` (or ``x.shape[-1]``) compared with 3
  or 7 is the same branching in disguise and is flagged outside ``measures``.
* Tests: no ``pytest.xfail`` / ``pytest.mark.xfail`` (``mark.xfail``, ``from pytest import
  xfail``), and no skip without a reason: ``pytest.skip()``, a bare ``@pytest.mark.skip``,
  ``pytest.mark.skip()``, ``pytest.mark.skipif(cond)`` without ``reason=`` (or an empty one).
* Shadowing: a folder ``x/`` next to ``x.py`` (the folder wins once it has an ``__init__.py``),
  and a folder of ``.py`` files without ``__init__.py`` (an accidental namespace package), fail.
"""

from __future__ import annotations

import ast
import importlib.util
import itertools
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib as _tomllib
else:  # Python 3.10: the same parser, as a package (pytest depends on it there)
    import tomli as _tomllib

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"

#: Layer of each module (dotted, relative to prru_pin), read from the one tier contract,
#: ``[tool.prru_pin.layers]`` in pyproject.toml (the documentation's layer table renders it).
LAYERS: dict[str, float] = {
    name: float(layer)
    for name, layer in _tomllib.loads(PYPROJECT.read_text())["tool"]["prru_pin"]["layers"].items()
}
ROOT = "__init__"  # the package's own __init__ (exempt: it re-exports everything)
MIN_EXISTING = 10  # LAYERS entries that must exist, so the layer tests cannot pass vacuously
MAX_FUNCTION_LINES = 100
KIND_STRINGS = frozenset({"pose", "position", "point", "6d", "3d"})
DIM_STRINGS = frozenset({"6d", "3d"})
KIND_MODULE = "measures"  # may compare with "pose", "position", "point"; owns shape[1] tests
DIM_MODULE = "closures"  # may compare with "6d", "3d"
SHAPE_WIDTHS = frozenset({3, 7})
PRIVATE_OK = frozenset({"_json"})  # private helpers of these modules may be imported by name


# ----------------------------------------------------------------------------------------------
# Parsing


@dataclass(frozen=True)
class Module:
    name: str  # dotted, relative to prru_pin; ROOT for the package __init__
    path: str  # for messages: "prru_pin/calibration/identify.py"
    tree: ast.Module
    is_package: bool  # an __init__.py


@dataclass(frozen=True)
class Package:
    files: tuple[Module, ...]  # every parsed file, shadowed ones included
    modules: dict[str, Module]  # what `import prru_pin.<name>` would load
    errors: tuple[str, ...]  # files that do not parse


@dataclass(frozen=True)
class ImportRef:
    dst: str  # the prru_pin module depended on (ROOT for the package __init__)
    lineno: int
    context: str  # "top-level", "lazy", "TYPE_CHECKING"
    name: str | None  # the name taken from dst when it is not a module (`from .x import name`)
    bound: tuple[str, str] | None  # (local name, the prru_pin module it refers to), if any


@dataclass(frozen=True)
class Edge:
    src: str
    dst: str
    where: str  # "prru_pin/model.py:359"
    context: str


def module_name(rel: Path) -> tuple[str, bool]:
    """("calibration.identify", False) for calibration/identify.py; (ROOT, True) for __init__.py."""
    parts = list(rel.with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts.pop()
    return ".".join(parts) or ROOT, is_package


def parse_module(rel: str, source: str, prefix: str = "prru_pin") -> Module:
    name, is_package = module_name(Path(rel))
    return Module(name, f"{prefix}/{rel}", ast.parse(source, filename=rel), is_package)


def synthetic(sources: Mapping[str, str]) -> dict[str, Module]:
    """Modules from {relative file path: source}, for the self-tests."""
    return {m.name: m for m in (parse_module(rel, src) for rel, src in sources.items())}


def package_dir() -> Path:
    spec = importlib.util.find_spec("prru_pin")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("prru_pin is not installed in this environment (pip install -e .)")
    return Path(next(iter(spec.submodule_search_locations)))


def _python_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def load_package(folder: Path) -> Package:
    files, errors = [], []
    for path in _python_files(folder):
        rel = path.relative_to(folder).as_posix()
        try:
            files.append(parse_module(rel, path.read_text(encoding="utf-8"), folder.name))
        except SyntaxError as exc:
            errors.append(f"{folder.name}/{rel}:{exc.lineno}: {exc.msg}")
    modules: dict[str, Module] = {}
    for module in files:  # a package (x/__init__.py) wins over a flat module x.py, as in Python
        if module.name not in modules or module.is_package:
            modules[module.name] = module
    return Package(tuple(files), modules, tuple(errors))


# ----------------------------------------------------------------------------------------------
# Imports


def _dotted(node: ast.AST) -> str | None:
    """'a.b.c' for Name/Attribute chains, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


# Imports under `if TYPE_CHECKING:` are counted like any other (tagged "TYPE_CHECKING" in messages):
# a type-only import still makes the lower module depend on the higher one's vocabulary.
def _is_type_checking(test: ast.expr) -> bool:
    return _dotted(test) in {"TYPE_CHECKING", "typing.TYPE_CHECKING"}


def _walk_with_context(tree: ast.AST) -> Iterator[tuple[ast.AST, str]]:
    """Every node with where it runs: "top-level", "lazy" (in a function), "TYPE_CHECKING"."""
    stack: list[tuple[ast.AST, str]] = [(tree, "top-level")]
    while stack:
        node, context = stack.pop()
        yield node, context
        for child in ast.iter_child_nodes(node):
            inner = context
            if isinstance(node, ast.If) and _is_type_checking(node.test) and child in node.body:
                inner = "TYPE_CHECKING"
            elif context == "top-level" and isinstance(
                node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
            ):
                inner = "lazy"
            stack.append((child, inner))


def _join(base: str, name: str) -> str:
    return ".".join(p for p in (base, name) if p and p != ROOT)


def _base_package(module: Module, level: int) -> str | None:
    """The package that a relative import of this level starts from ("" for prru_pin)."""
    parts = [] if module.name == ROOT else module.name.split(".")
    if not module.is_package:
        parts = parts[:-1]
    drop = level - 1
    return None if drop > len(parts) else ".".join(parts[: len(parts) - drop])


def _absolute(dotted: str) -> str | None:
    """'x.y' for 'prru_pin.x.y', '' for 'prru_pin', None outside the package."""
    if dotted == "prru_pin":
        return ""
    return dotted.removeprefix("prru_pin.") if dotted.startswith("prru_pin.") else None


def iter_imports(module: Module, known: Iterable[str]) -> Iterator[ImportRef]:
    """Every dependency of module on another prru_pin module; known: the module names."""
    known = set(known)
    for node, context in _walk_with_context(module.tree):
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.Import):
            for alias in node.names:
                dst = _absolute(alias.name)
                if dst is not None:  # `import prru_pin.x` binds prru_pin, `... as y` binds x
                    bound = (alias.asname, dst or ROOT) if alias.asname else ("prru_pin", ROOT)
                    yield ImportRef(dst or ROOT, line, context, None, bound)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _base_package(module, node.level)
                if base is not None and node.module:
                    base = _join(base, node.module)
            else:
                base = _absolute(node.module or "")
            if base is None:
                continue
            for alias in node.names:
                candidate = _join(base, alias.name)
                if alias.name != "*" and candidate in known:
                    bound = (alias.asname or alias.name, candidate)
                    yield ImportRef(candidate, line, context, None, bound)
                else:
                    yield ImportRef(base or ROOT, line, context, alias.name, None)
        elif isinstance(node, ast.Call) and (_dotted(node.func) or "").endswith("import_module"):
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                dst = _absolute(arg.value)
                if dst is not None:
                    yield ImportRef(dst or ROOT, line, context, None, None)


def _assigns_version(root: Module | None) -> bool:
    if root is None:
        return False
    for node in root.tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if isinstance(node, ast.Assign | ast.AnnAssign) and any(
            isinstance(t, ast.Name) and t.id == "__version__" for t in targets
        ):
            return True
    return False


def known_modules(modules: Mapping[str, Module], planned: Iterable[str] = ()) -> set[str]:
    """Existing modules, and planned ones that could exist (not below an existing flat module)."""
    flat = {name for name, module in modules.items() if not module.is_package}

    def possible(name: str) -> bool:
        parts = name.split(".")
        return not any(".".join(parts[:i]) in flat for i in range(1, len(parts)))

    return set(modules) | {name for name in planned if possible(name)}


def build_graph(
    modules: Mapping[str, Module], planned: Iterable[str] = ()
) -> dict[str, list[Edge]]:
    """module -> its import edges (one per import statement) inside the package."""
    known = known_modules(modules, planned)
    version_ok = _assigns_version(modules.get(ROOT))
    graph: dict[str, list[Edge]] = {}
    for module in modules.values():
        edges = graph.setdefault(module.name, [])
        for ref in sorted(iter_imports(module, known), key=lambda r: r.lineno):
            if ref.dst == module.name or (
                ref.dst == ROOT and ref.name == "__version__" and version_ok
            ):
                continue
            edge = Edge(module.name, ref.dst, f"{module.path}:{ref.lineno}", ref.context)
            if edge not in edges:
                edges.append(edge)
    return graph


# ----------------------------------------------------------------------------------------------
# Graph checks


def _successors(graph: Mapping[str, Sequence[Edge]], node: str) -> list[str]:
    return sorted({e.dst for e in graph.get(node, ())})


def _shortest_path(
    graph: Mapping[str, Sequence[Edge]], src: str, dst: str, allowed: Callable[[str], bool]
) -> list[str] | None:
    """[src, ..., dst] through allowed nodes (src itself is always allowed), or None."""
    parent: dict[str, str | None] = {src: None}
    queue = deque([src])
    while queue:
        node = queue.popleft()
        if node == dst:
            path = [node]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])
            return path[::-1]
        for nxt in _successors(graph, node):
            if nxt not in parent and allowed(nxt):
                parent[nxt] = node
                queue.append(nxt)
    return None


def describe_path(graph: Mapping[str, Sequence[Edge]], path: Sequence[str]) -> str:
    """'a -> b (prru_pin/a.py:3, lazy) -> a (prru_pin/b.py:1)'."""
    text = path[0]
    for src, dst in itertools.pairwise(path):
        edge = next(e for e in graph[src] if e.dst == dst)
        context = "" if edge.context == "top-level" else f", {edge.context}"
        text += f" -> {dst} ({edge.where}{context})"
    return text


def check_layers_table(modules: Iterable[str], layers: Mapping[str, float]) -> list[str]:
    """Every module is in LAYERS, and enough of LAYERS exists for the checks to mean something."""
    names = set(modules) - {ROOT}
    out = [
        f"prru_pin.{name} is not in LAYERS: add it to [tool.prru_pin.layers] in pyproject.toml"
        for name in sorted(names - set(layers))
    ]
    existing = names & set(layers)
    if len(existing) < MIN_EXISTING:
        out.append(
            f"only {len(existing)} LAYERS entries exist in the package ({sorted(existing)}); "
            f"need at least {MIN_EXISTING} (is the package folder right?)"
        )
    return out


def check_layer_order(
    module: str, graph: Mapping[str, Sequence[Edge]], layers: Mapping[str, float]
) -> list[str]:
    """module's imports go to its own layer or lower, and same-layer imports close no cycle."""
    if module == ROOT or module not in layers:
        return []  # ROOT is exempt; a module missing from LAYERS is check_layers_table's job
    out = []
    mine = layers[module]
    for edge in graph.get(module, ()):
        context = "" if edge.context == "top-level" else f" [{edge.context}]"
        if edge.dst == ROOT:
            out.append(
                f"{edge.where}: {module} imports the package __init__ (prru_pin){context}: "
                "import the name from the submodule that defines it"
            )
        elif edge.dst not in layers:
            out.append(f"{edge.where}: {module} imports prru_pin.{edge.dst}, not in LAYERS")
        elif layers[edge.dst] > mine:
            out.append(
                f"{edge.where}: {module} (layer {mine}) imports {edge.dst} "
                f"(layer {layers[edge.dst]}){context}: a lower layer may not import a higher one"
            )
        elif layers[edge.dst] == mine:
            back = _shortest_path(graph, edge.dst, module, lambda m: layers.get(m) == mine)
            if back:
                cycle = describe_path(graph, [module, *back])
                out.append(f"{edge.where}: import cycle within layer {mine}: {cycle}")
    return out


def _strongly_connected(graph: Mapping[str, Sequence[Edge]]) -> list[list[str]]:
    """Tarjan's algorithm; components of one node are included."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in _successors(graph, node):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def check_acyclic(graph: Mapping[str, Sequence[Edge]]) -> list[str]:
    """One cycle per strongly connected component of the whole import graph."""
    out = []
    for component in _strongly_connected(graph):
        if len(component) < 2:
            continue
        start, members = component[0], set(component)
        paths = [
            _shortest_path(graph, nxt, start, members.__contains__)
            for nxt in _successors(graph, start)
            if nxt in members
        ]
        back = min((p for p in paths if p), key=len)
        out.append(f"import cycle: {describe_path(graph, [start, *back])}")
    return out


# ----------------------------------------------------------------------------------------------
# Per-file checks


def check_function_length(module: Module, max_lines: int = MAX_FUNCTION_LINES) -> list[str]:
    """Functions and methods longer than max_lines, from the `def` line to the last line."""
    out = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                length = child.end_lineno - child.lineno + 1
                if length > max_lines:
                    out.append(
                        f"{module.path}:{child.lineno}: {prefix}{child.name}() is {length} lines "
                        f"(max {max_lines})"
                    )
                visit(child, f"{prefix}{child.name}.<locals>.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(module.tree, "")
    return out


def _banned_strings(module: str) -> frozenset[str]:
    banned = set(KIND_STRINGS)
    if module == KIND_MODULE:
        banned -= KIND_STRINGS - DIM_STRINGS
    if module == DIM_MODULE:
        banned -= DIM_STRINGS
    return frozenset(banned)


def _literal_hit(node: ast.expr, banned: frozenset[str], containers: bool) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in banned:
        return node.value
    if containers and isinstance(node, ast.Tuple | ast.List | ast.Set):
        return next((h for e in node.elts if (h := _literal_hit(e, banned, False))), None)
    return None


def _is_shape_column(node: ast.expr) -> bool:
    """x.shape[1] or x.shape[-1]."""
    if not (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)):
        return False
    index = node.slice
    if isinstance(index, ast.UnaryOp) and isinstance(index.op, ast.USub):
        index = index.operand
    return node.value.attr == "shape" and isinstance(index, ast.Constant) and index.value == 1


def _is_width(node: ast.expr) -> bool:
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return any(_is_width(e) for e in node.elts)
    return isinstance(node, ast.Constant) and type(node.value) is int and node.value in SHAPE_WIDTHS


def _by_line(violations: Iterable[str]) -> list[str]:
    """Sorted by (file, line) for messages that start with "path:line:"."""

    def key(text: str) -> tuple[str, int, str]:
        path, line, _ = [*text.split(":", 2), "", ""][:3]
        return (path, int(line) if line.isdigit() else 0, text)

    return sorted(violations, key=key)


def _short(node: ast.AST) -> str:
    text = ast.unparse(node)
    return text if len(text) <= 80 else text[:77] + "..."


def check_kind_comparisons(module: Module) -> list[str]:
    """No branching on kind strings outside their owners, and no shape[1] == 3/7 tests."""
    banned = _banned_strings(module.name)
    out = []
    for node in ast.walk(module.tree):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            for op, left, right in zip(node.ops, operands, operands[1:], strict=False):
                membership = isinstance(op, ast.In | ast.NotIn)
                if isinstance(op, ast.Eq | ast.NotEq | ast.Is | ast.IsNot | ast.In | ast.NotIn):
                    hit = _literal_hit(left, banned, False) or _literal_hit(
                        right, banned, membership
                    )
                    if hit:
                        out.append(
                            f"{module.path}:{node.lineno}: compares with the kind string {hit!r}: "
                            f"`{_short(node)}` (resolve the name through its registry instead)"
                        )
                shape = (_is_shape_column(left) and _is_width(right)) or (
                    _is_shape_column(right) and _is_width(left)
                )
                if shape and module.name != KIND_MODULE:
                    out.append(
                        f"{module.path}:{node.lineno}: tests an array width for the kind: "
                        f"`{_short(node)}` (ask the measure/closure object instead)"
                    )
        elif isinstance(node, ast.MatchValue) and (hit := _literal_hit(node.value, banned, False)):
            out.append(
                f"{module.path}:{node.lineno}: `case {hit!r}:` branches on a kind string "
                "(resolve the name through its registry instead)"
            )
    return _by_line(out)


def _qualified(module: str) -> str:
    return "prru_pin" if module == ROOT else f"prru_pin.{module}"


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def check_private_imports(module: Module, known: Iterable[str]) -> list[str]:
    """No `from .x import _helper`, and no `x._helper` through an imported prru_pin module."""
    known = set(known)
    refs = list(iter_imports(module, known))
    out = [
        f"{module.path}:{ref.lineno}: imports the private name {ref.name} from "
        f"{_qualified(ref.dst)} (make it public, or move it to a shared module)"
        for ref in refs
        if ref.name and _is_private(ref.name) and ref.dst not in PRIVATE_OK | {module.name}
    ]
    aliases = dict(ref.bound for ref in refs if ref.bound)
    inner = {id(n.value) for n in ast.walk(module.tree) if isinstance(n, ast.Attribute)}
    for node in ast.walk(module.tree):
        if not isinstance(node, ast.Attribute) or id(node) in inner:
            continue
        dotted = _dotted(node)
        root, *attrs = (dotted or "").split(".")
        if root not in aliases:
            continue
        target = aliases[root]
        for attr in attrs:
            if _join(target, attr) in known:
                target = _join(target, attr)
                continue
            if _is_private(attr) and target not in PRIVATE_OK and target != module.name:
                out.append(
                    f"{module.path}:{node.lineno}: uses the private name {attr} of "
                    f"{_qualified(target)}: `{_short(node)}`"
                )
            break
    return _by_line(out)


def _has_reason(call: ast.Call, positional: bool) -> bool:
    values = [kw.value for kw in call.keywords if kw.arg in {"reason", "msg"}]
    if positional:
        values += call.args[:1]
    return any(not (isinstance(v, ast.Constant) and not v.value) for v in values)


def check_no_xfail(module: Module) -> list[str]:
    """No xfail in any form, and no skip without a reason (searched in the AST, not the text)."""
    out = []
    called = {id(n.func) for n in ast.walk(module.tree) if isinstance(n, ast.Call)}
    for node in ast.walk(module.tree):
        where = f"{module.path}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.ImportFrom) and node.module == "pytest":
            if any(a.name == "xfail" for a in node.names):
                out.append(f"{where}: imports pytest.xfail: fix the test, or delete it")
        elif isinstance(node, ast.Attribute):
            dotted = _dotted(node)
            if node.attr == "xfail" and _dotted(node.value) in {"pytest", "pytest.mark", "mark"}:
                out.append(f"{where}: `{_short(node)}`: fix the test, or delete it")
            elif dotted in {"pytest.mark.skip", "mark.skip"} and id(node) not in called:
                out.append(f"{where}: bare @{dotted} has no reason: add reason=...")
        if isinstance(node, ast.Call):
            func = _dotted(node.func)
            if func in {"pytest.skip", "pytest.mark.skip", "mark.skip"}:
                missing = not _has_reason(node, positional=True)
            elif func in {"pytest.mark.skipif", "mark.skipif"}:
                missing = not _has_reason(node, positional=False)
            else:
                continue
            if missing:
                out.append(f"{where}: `{_short(node)}` has no reason: add reason=...")
    return _by_line(out)


def check_shadowing(folder: Path) -> list[str]:
    """No folder x/ next to x.py, and no folder of .py files without __init__.py."""
    out = []
    for sub in sorted(p for p in folder.rglob("*") if p.is_dir() and p.name != "__pycache__"):
        rel = f"{folder.name}/{sub.relative_to(folder).as_posix()}"
        if sub.with_suffix(".py").exists():
            out.append(
                f"{rel}/ and {rel}.py both claim the module name: finish the move (the folder wins "
                "as soon as it has an __init__.py) and delete the other"
            )
        if any(sub.glob("*.py")) and not (sub / "__init__.py").exists():
            out.append(
                f"{rel}/ holds .py files but no __init__.py (an accidental namespace package)"
            )
    return out


# ----------------------------------------------------------------------------------------------
# The package and the tests, parsed once at collection

PACKAGE_DIR = package_dir()
PACKAGE = load_package(PACKAGE_DIR)
GRAPH = build_graph(PACKAGE.modules, LAYERS)
KNOWN = known_modules(PACKAGE.modules, LAYERS)
TESTS_DIR = Path(__file__).resolve().parent
TESTS = load_package(TESTS_DIR)


def _file_id(module: Module) -> str:
    return module.path.split("/", 1)[1]


def _fail_if(violations: list[str], what: str) -> None:
    assert not violations, f"{len(violations)} {what}:\n  " + "\n  ".join(violations)


def test_every_file_parses():
    _fail_if([*PACKAGE.errors, *TESTS.errors], "files that do not parse")


def test_no_shadowed_modules():
    _fail_if(check_shadowing(PACKAGE_DIR), "shadowing problems")


def test_every_module_is_in_layers():
    _fail_if(check_layers_table(PACKAGE.modules, LAYERS), "LAYERS table problems")


@pytest.mark.parametrize("module", sorted(PACKAGE.modules), ids=str)
def test_layer_order(module):
    _fail_if(check_layer_order(module, GRAPH, LAYERS), f"layer violations in prru_pin.{module}")


def test_import_graph_is_acyclic():
    _fail_if(check_acyclic(GRAPH), "import cycles")


@pytest.mark.parametrize("module", PACKAGE.files, ids=_file_id)
def test_function_length(module):
    _fail_if(check_function_length(module), f"functions over {MAX_FUNCTION_LINES} lines")


@pytest.mark.parametrize("module", PACKAGE.files, ids=_file_id)
def test_no_kind_string_branching(module):
    _fail_if(check_kind_comparisons(module), "comparisons on kinds")


@pytest.mark.parametrize("module", PACKAGE.files, ids=_file_id)
def test_private_helpers_stay_private(module):
    _fail_if(check_private_imports(module, KNOWN), "uses of another module's private names")


@pytest.mark.parametrize("module", TESTS.files, ids=_file_id)
def test_no_xfail_or_reasonless_skip(module):
    _fail_if(check_no_xfail(module), "xfail / skip-without-reason")


# ----------------------------------------------------------------------------------------------
# Self-tests: each checker can fail


def _graph(sources: Mapping[str, str], planned: Iterable[str] = ()) -> dict[str, list[Edge]]:
    return build_graph(synthetic(sources), planned)


def test_selfcheck_module_names():
    assert module_name(Path("calibration/identify.py")) == ("calibration.identify", False)
    assert module_name(Path("calibration/__init__.py")) == ("calibration", True)
    assert module_name(Path("__init__.py")) == (ROOT, True)


def test_selfcheck_import_resolution():
    graph = _graph(
        {
            "__init__.py": "from .a import f\n__version__ = '1'\n",
            "a.py": "import prru_pin.b\nfrom prru_pin import c\nfrom prru_pin.d import g\n",
            "b.py": "from . import __version__\n",
            "c.py": "def f():\n    from .calibration import identify\n",
            "d.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import A\n",
            "calibration/__init__.py": "from .identify import run\n",
            "calibration/identify.py": "from ..a import f\nfrom . import registration\n",
            "calibration/registration.py": "import importlib as il\nil.import_module('prru_pin.a')",
            "e.py": "from . import helper\n",
        }
    )
    dsts = {src: {(e.dst, e.context) for e in edges} for src, edges in graph.items()}
    assert dsts["a"] == {("b", "top-level"), ("c", "top-level"), ("d", "top-level")}
    assert dsts["b"] == set()  # __version__ is assigned in the package __init__
    assert dsts["c"] == {("calibration.identify", "lazy")}
    assert dsts["d"] == {("a", "TYPE_CHECKING")}
    assert dsts["calibration"] == {("calibration.identify", "top-level")}
    assert dsts["calibration.identify"] == {
        ("a", "top-level"),
        ("calibration.registration", "top-level"),
    }
    assert dsts["calibration.registration"] == {("a", "top-level")}
    assert dsts["e"] == {(ROOT, "top-level")}  # helper is not a module: the package __init__
    flat = _graph(
        {"__init__.py": "from .calibration import simulate\n", "calibration.py": ""}, LAYERS
    )
    assert [e.dst for e in flat[ROOT]] == ["calibration"]  # not the planned calibration.simulate


def test_selfcheck_layer_order_fails():
    layers = {"low": 0, "high": 1, "a": 2, "b": 2, "c": 2}
    graph = _graph(
        {
            "__init__.py": "",
            "low.py": "def f():\n    from .high import g\n",
            "high.py": "from . import helper\n",
            "a.py": "from .b import x\n",
            "b.py": "from . import a\n",
            "c.py": "from .a import x\n",
        }
    )
    [upward] = check_layer_order("low", graph, layers)
    assert "low (layer 0) imports high (layer 1) [lazy]" in upward
    [package] = check_layer_order("high", graph, layers)
    assert "imports the package __init__" in package
    [cycle] = check_layer_order("a", graph, layers)
    assert "cycle within layer 2: a -> b (prru_pin/a.py:1) -> a (prru_pin/b.py:1)" in cycle
    assert check_layer_order("c", graph, layers) == []  # same layer, no cycle


def test_selfcheck_version_needs_an_assignment():
    graph = _graph(
        {"__init__.py": "from .v import __version__\n", "io.py": "from . import __version__\n"}
    )
    assert [e.dst for e in graph["io"]] == [ROOT]


def test_selfcheck_acyclic_fails():
    graph = _graph({"a.py": "from . import b\n", "b.py": "def f():\n    from .a import x\n"})
    [cycle] = check_acyclic(graph)
    assert cycle == "import cycle: a -> b (prru_pin/a.py:1) -> a (prru_pin/b.py:2, lazy)"
    assert check_acyclic(_graph({"a.py": "from . import b\n", "b.py": ""})) == []


def test_selfcheck_layers_table_fails():
    problems = check_layers_table(["exceptions", "newthing", ROOT], LAYERS)
    assert any("prru_pin.newthing is not in LAYERS" in p for p in problems)
    assert any("need at least" in p for p in problems)  # only one entry exists: vacuous
    assert check_layers_table(list(LAYERS)[:MIN_EXISTING], LAYERS) == []


def test_selfcheck_function_length_fails():
    body = "".join(f"    x{i} = {i}\n" for i in range(99))
    source = "@decorator\ndef long():\n" + body + "    return 0\n"  # 101 lines from `def`
    [problem] = check_function_length(parse_module("m.py", source))
    assert problem == "prru_pin/m.py:2: long() is 101 lines (max 100)"
    method = "class C:\n    def ok(self):\n" + "".join(f"        x{i} = {i}\n" for i in range(99))
    assert check_function_length(parse_module("m.py", method)) == []  # 100 lines exactly
    nested = "class C:\n    def m(self):\n        def inner():\n" + body.replace("    ", " " * 12)
    outer, inner = check_function_length(parse_module("m.py", nested + "            return 0\n"))
    assert "m.py:2: C.m() is 102 lines" in outer
    assert "m.py:3: C.m.<locals>.inner() is 101 lines" in inner


@pytest.mark.parametrize(
    "source",
    [
        'if m == "pose":\n    pass\n',
        'ok = "position" != kind\n',
        'ok = kind in ("point", "other")\n',
        'ok = kind not in {"6d"}\n',
        'match kind:\n    case "3d":\n        pass\n',
        'match kind:\n    case "pose" | "other":\n        pass\n',
        "ok = y.shape[1] == 7\n",
        "ok = 3 != y.shape[-1]\n",
        "ok = y.shape[1] in (3, 7)\n",
    ],
    ids=[
        "eq",
        "ne-reversed",
        "in-tuple",
        "not-in-set",
        "match",
        "match-or",
        "shape",
        "shape-1",
        "shape-in",
    ],
)
def test_selfcheck_kind_comparisons_fail(source):
    assert len(check_kind_comparisons(parse_module("kinematics.py", source))) == 1


def test_selfcheck_kind_comparisons_owners():
    measures = parse_module("measures.py", 'a = k == "pose"\nb = k == "6d"\nc = y.shape[1] == 7\n')
    [problem] = check_kind_comparisons(measures)
    assert "'6d'" in problem
    closures = parse_module("closures.py", 'a = k == "3d"\nb = k == "point"\n')
    [problem] = check_kind_comparisons(closures)
    assert "'point'" in problem
    fine = parse_module(
        "kinematics.py", 'MEASURES["pose"]\nok = k == "posed"\nz = y.shape[0] == 7\n'
    )
    assert check_kind_comparisons(fine) == []


@pytest.mark.parametrize(
    "source",
    [
        'pytest.xfail("x")\n',
        "@pytest.mark.xfail\ndef test():\n    pass\n",
        "@pytest.mark.xfail(reason='x')\ndef test():\n    pass\n",
        "from pytest import xfail\n",
        "pytest.skip()\n",
        'pytest.skip("")\n',
        "@pytest.mark.skip\ndef test():\n    pass\n",
        "@pytest.mark.skip()\ndef test():\n    pass\n",
        "@pytest.mark.skipif(True)\ndef test():\n    pass\n",
        "p = pytest.param(1, marks=pytest.mark.xfail)\n",
    ],
    ids=[
        "xfail-call",
        "mark",
        "mark-called",
        "import",
        "skip",
        "skip-empty",
        "bare-skip",
        "skip-no-reason",
        "skipif",
        "param-marks",
    ],
)
def test_selfcheck_no_xfail_fails(source):
    assert len(check_no_xfail(parse_module("test_x.py", source, "tests"))) == 1


def test_selfcheck_skip_with_reason_passes():
    source = (
        'pytest.skip("no display")\n'
        "@pytest.mark.skip(reason='slow')\ndef a():\n    pass\n"
        "@pytest.mark.skipif(sys.platform == 'win32', reason=f'{x}')\ndef b():\n    pass\n"
        "text = 'pytest.xfail(\"literal strings are not calls\")'\n"
    )
    assert check_no_xfail(parse_module("test_x.py", source, "tests")) == []


@pytest.mark.parametrize(
    "source",
    [
        "from .kinematics import _scratch\n",
        "from prru_pin.kinematics import solve, _scratch as s\n",
        "from . import _helper\n",  # not a module: a private name of the package __init__
        "from . import kinematics\nkinematics._scratch()\n",
        "from . import kinematics as kin\ny = kin._scratch.attr\n",
        "import prru_pin.kinematics\nprru_pin.kinematics._scratch()\n",
        "import prru_pin.kinematics as k\nk._scratch()\n",
    ],
    ids=["from", "absolute-alias", "package", "attribute", "alias-chain", "dotted", "import-as"],
)
def test_selfcheck_private_imports_fail(source):
    module = parse_module("model.py", source)
    assert len(check_private_imports(module, ["kinematics", "model", ROOT])) == 1


def test_selfcheck_private_imports_allowed():
    source = (
        "from ._json import _dump\nfrom . import _json\n_json._load()\n"
        "from . import __version__\nfrom .kinematics import solve\n"
        "import numpy as np\nnp._internal\nself._cache = 1\n"
    )
    module = parse_module("io.py", source)
    assert check_private_imports(module, ["kinematics", "_json", "io", ROOT]) == []


def test_selfcheck_shadowing_fails(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "calibration").mkdir(parents=True)
    (pkg / "calibration.py").write_text("")
    (pkg / "loose").mkdir()
    (pkg / "loose" / "m.py").write_text("")
    problems = check_shadowing(pkg)
    assert len(problems) == 2
    assert "pkg/calibration/ and pkg/calibration.py both claim" in problems[0]
    assert "pkg/loose/ holds .py files but no __init__.py" in problems[1]
    (pkg / "calibration" / "__init__.py").write_text("x = 1\n")
    assert load_package(pkg).modules["calibration"].is_package  # the folder wins, as in Python


def test_every_subpackage_is_packaged():
    """pyproject's explicit package list names every subpackage of the tree (a wheel without one
    would import in a checkout and fail once installed)."""
    listed = set(_tomllib.loads(PYPROJECT.read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(("prru_pin", *init.parent.relative_to(PACKAGE_DIR).parts)).rstrip(".")
        for init in PACKAGE_DIR.rglob("__init__.py")
    }
    assert found <= listed, sorted(found - listed)
