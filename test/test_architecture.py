"""The house rules of docs/architecture.md, checked on the sources (no import is executed).

- the import graph of ``uosc_ros`` (every ``import``, module level or inside a function or
  a ``TYPE_CHECKING`` block) has no cycle;
- no import goes up the layers of :data:`LAYERS` (the layer of a module is that of its
  longest listed prefix; the list is ``tools/gen_architecture.py``'s, which also writes the
  doc's layer table, and the doc's table is what that script writes);
- no module is longer than ``MAX_LINES``, no function takes more than ``MAX_PARAMETERS``.

The checks are run on synthetic inputs too, so that a checker that always passes fails here.
"""

from __future__ import annotations

import ast
import importlib.util
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / 'uosc_ros'
MAX_LINES = 500
MAX_PARAMETERS = 12  # self and cls not counted


def _load_generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        'gen_architecture', ROOT / 'tools' / 'gen_architecture.py'
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GENERATOR = _load_generator()
# Bottom first: a module may import its own layer and those below (docs/architecture.md,
# whose layer table tools/gen_architecture.py writes from the same list).
LAYERS: tuple[tuple[str, ...], ...] = GENERATOR.prefixes()


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def sources() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob('*.py'))}


def imports_of(tree: ast.AST, modules: Iterable[str]) -> set[str]:
    """The package modules a module's source imports (``from a import b`` is ``a.b`` when
    that is a module, else ``a``)."""
    known = set(modules)
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in known)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module not in known:
                continue
            for alias in node.names:
                sub = f'{node.module}.{alias.name}'
                found.add(sub if sub in known else node.module)
    return found


def import_graph() -> dict[str, set[str]]:
    files = sources()
    return {
        name: imports_of(ast.parse(path.read_text()), files) - {name}
        for name, path in files.items()
    }


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def layer(module: str) -> int:
    """The layer of ``module`` (its longest listed prefix); KeyError when it has none."""
    best, depth = -1, -1
    for i, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + '.')) and len(prefix) > depth:
                best, depth = i, len(prefix)
    if best < 0:
        raise KeyError(module)
    return best


def upward_imports(graph: Mapping[str, set[str]]) -> list[str]:
    return sorted(
        f'{a} (layer {layer(a)}) imports {b} (layer {layer(b)})'
        for a, targets in graph.items()
        if a != 'uosc_ros'
        for b in targets
        if b != 'uosc_ros' and layer(b) > layer(a)
    )


def parameter_count(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
    return len([n for n in names if n not in ('self', 'cls')])


def test_the_import_graph_has_no_cycle() -> None:
    """Every import edge of the package, lazy ones included, forms no cycle."""
    graph = import_graph()
    assert len(graph) > 50 and graph['uosc_ros.core.controller']
    assert cycles(graph) == []


def test_the_cycle_finder_finds_cycles() -> None:
    """Control: a three-module circle and a two-module one are reported, a chain is not."""
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'e'}, 'e': {'d'}, 'f': {'a'}}
    assert sorted(cycles(graph)) == [['a', 'b', 'c'], ['d', 'e']]
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': set()}) == []


def test_every_module_has_a_layer_and_no_import_goes_up() -> None:
    """Shared types at the bottom, the tick above them, reactions and supervision above
    that, experiments and nodes on top: no module imports a higher layer."""
    graph = import_graph()
    for name in graph:
        if name != 'uosc_ros':
            layer(name)  # KeyError: a new top-level module needs its place in LAYERS
    assert upward_imports(graph) == []


def test_the_layer_check_sees_an_upward_import() -> None:
    """Control: the core importing the reaction layer is reported."""
    graph = {'uosc_ros.core.controller': {'uosc_ros.reactions.policy'}}
    assert upward_imports(graph) == [
        'uosc_ros.core.controller (layer 5) imports uosc_ros.reactions.policy (layer 6)'
    ]


@pytest.mark.parametrize('name', sorted(sources()))
def test_module_size_and_parameters(name: str) -> None:
    """A module holds one concept (≤ MAX_LINES lines); a function takes named structures,
    not dozens of positionals (≤ MAX_PARAMETERS)."""
    path = sources()[name]
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_LINES, f'{name}: {len(text.splitlines())} lines'
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            count = parameter_count(node)
            assert count <= MAX_PARAMETERS, f'{name}.{node.name}: {count} parameters'


def test_the_parameter_count_is_right() -> None:
    """Control: self is not counted, keyword-only and ``*args``/``**kwargs`` are."""
    fn = ast.parse('def f(self, a, /, b, *c, d, **e): pass').body[0]
    assert isinstance(fn, ast.FunctionDef)
    assert parameter_count(fn) == 5


def test_the_docs_layer_table_is_the_generated_one() -> None:
    """The layer table of docs/architecture.md is exactly what tools/gen_architecture.py
    writes from the list the import check enforces (rerun the script after editing it)."""
    doc = GENERATOR.DOC.read_text()
    assert GENERATOR.render(doc) == doc


def test_the_table_check_sees_a_drift() -> None:
    """Control: a table edited by hand, a module moved to another layer, a module that does
    not exist and missing markers are all seen."""
    doc = GENERATOR.DOC.read_text()
    edited = doc.replace('| 7 | `factory` |', '| 6 | `factory` |')
    assert edited != doc and GENERATOR.render(edited) != edited
    assert GENERATOR.render(doc.replace(GENERATOR.END, 'x' + GENERATOR.END)) == doc
    with pytest.raises(FileNotFoundError):
        GENERATOR.shown('no_such_module')
    with pytest.raises(ValueError):
        GENERATOR.render(doc.replace(GENERATOR.BEGIN, ''))
    assert GENERATOR.main(['--check']) == 0


# -- the doc's names --------------------------------------------------------------------

# Capitalised words of the doc's code that are not the package's: ROS message types, Python's.
NOT_OURS = frozenset({'JointState', 'Float64MultiArray', 'None', 'NaN'})
PATH = re.compile(r'[\w./-]*\w\.(?:py|md|yaml)\b|[\w/]+/(?=`)')
CODE_SPAN = re.compile(r'`([^`\n]+)`')
REFERENCE = re.compile(r'[A-Za-z_][\w./]*\w(?:\(\))?|[A-Za-z_]')
BLOCK_TOKEN = re.compile(r'(?<![\w/~])[A-Za-z_][\w./]*\w')


def _targets(node: ast.AST) -> Iterable[ast.AST]:
    """What an assignment statement binds (every node of its targets: names, attributes)."""
    if isinstance(node, ast.Assign):
        for target in node.targets:
            yield from ast.walk(target)
    elif isinstance(node, ast.AnnAssign):
        yield node.target


def defined_names() -> tuple[dict[str, set[str]], dict[str, set[str]], dict[str, list[str]]]:
    """Per module its top-level names (definitions, assignments, imports); per class name
    its attributes (methods, class-level names, ``self.x`` assignments) and its bases."""
    modules: dict[str, set[str]] = {}
    attributes: dict[str, set[str]] = {}
    bases: dict[str, list[str]] = {}
    for name, path in sources().items():
        tree = ast.parse(path.read_text())
        top = modules[name] = set()
        for node in tree.body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                top.add(node.name)
            elif isinstance(node, ast.Import | ast.ImportFrom):
                top.update((a.asname or a.name).split('.')[0] for a in node.names)
            top.update(t.id for t in _targets(node) if isinstance(t, ast.Name))
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            found = attributes.setdefault(cls.name, set())
            names = [b.id for b in cls.bases if isinstance(b, ast.Name)]
            bases.setdefault(cls.name, []).extend(names)
            for node in cls.body:
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    found.add(node.name)
                found.update(t.id for t in _targets(node) if isinstance(t, ast.Name))
            for inner in ast.walk(cls):
                found.update(
                    t.attr
                    for t in _targets(inner)
                    if isinstance(t, ast.Attribute)
                    and isinstance(t.value, ast.Name)
                    and t.value.id == 'self'
                )
    return modules, attributes, bases


def _has_attribute(cls: str, attr: str, attributes: Mapping[str, set[str]],
                   bases: Mapping[str, list[str]]) -> bool:  # fmt: skip
    if attr in attributes.get(cls, set()):
        return True
    return any(_has_attribute(b, attr, attributes, bases) for b in bases.get(cls, []))


def missing_names(text: str) -> list[str]:
    """The paths and code names of a markdown text that name nothing in the repository.

    Paths (``core/reaction.py``, ``docs/recovery.md``, a backticked ``qp/``) must exist in
    the repository or ``uosc_ros/``. Backticked names and the dotted names of code blocks
    are checked when they start with a class (``ControllerCore.step``: the class exists and
    has the attribute) or a module of ``uosc_ros`` (``factory.build_stack``,
    ``nodes/controller_node._on_joint_state``); other words (``fault_plan.kind``) are not
    code names and are left alone."""
    modules, attributes, bases = defined_names()
    missing = [
        p for p in PATH.findall(text) if not ((ROOT / p).exists() or (PACKAGE / p).exists())
    ]
    blocks = text.split('```')
    tokens = [t for b in blocks[1::2] for t in BLOCK_TOKEN.findall(b)]
    for prose in blocks[0::2]:
        tokens += [s for s in CODE_SPAN.findall(prose) if REFERENCE.fullmatch(s)]
    for token in tokens:
        parts = token.removesuffix('()').replace('/', '.').strip('.').split('.')
        if parts[0] == 'uosc_ros':
            parts = parts[1:] or parts
        if parts[-1] in ('py', 'md', 'yaml'):
            continue  # a path, checked above
        if parts[0][0].isupper():
            cls = parts[0]
            if cls in NOT_OURS or cls.isupper():  # not ours, or a constant (LAYERS)
                continue
            if cls not in attributes:
                missing.append(token)
            elif len(parts) > 1 and not _has_attribute(cls, parts[1], attributes, bases):
                missing.append(token)
            continue
        if f'uosc_ros.{parts[0]}' not in modules:
            continue  # not a code name
        depth = max(i for i in range(1, len(parts) + 1)
                    if 'uosc_ros.' + '.'.join(parts[:i]) in modules)  # fmt: skip
        module, rest = 'uosc_ros.' + '.'.join(parts[:depth]), parts[depth:]
        if not rest:
            continue
        if rest[0] not in modules[module]:
            missing.append(token)
        elif len(rest) > 1 and not _has_attribute(rest[0], rest[1], attributes, bases):
            missing.append(token)
    return sorted(set(missing))


def test_every_module_and_name_the_doc_gives_exists() -> None:
    """Every path docs/architecture.md gives exists, and every class, method, attribute and
    module-level name it gives in code (backticks, the tick's diagram) is in the code."""
    assert missing_names(GENERATOR.DOC.read_text()) == []


def test_the_name_check_sees_a_missing_name() -> None:
    """Control: a missing file, class, method and module-level name are reported; words that
    are not code names are not."""
    text = (
        'see core/nowhere.py and `qp/`; `ControllerCore.step`, `ControllerCore.no_such`, '
        '`NoSuchClass`, `factory.build_stack`, `factory.no_such`, `fault_plan.kind`\n'
        '```\nJointState ─► ControllerNode._on_joint_state ─► RobotModel.nothing\n```\n'
    )
    assert missing_names(text) == [
        'ControllerCore.no_such', 'NoSuchClass', 'RobotModel.nothing', 'core/nowhere.py',
        'factory.no_such',
    ]  # fmt: skip
