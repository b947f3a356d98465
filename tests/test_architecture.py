"""The package's layers (docs/architecture.md): data flow one way, so a module imports only from its own room
or from rooms below it. Read from the source with :mod:`ast`, including imports inside functions; imports under
``if TYPE_CHECKING:`` (annotations only) are allowed in any direction."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import flexarm

PACKAGE = Path(flexarm.__file__).parent

#: rooms from the bottom up; a room may import any room of a lower row, and rooms of one row do not import each
#: other. The same order is written out, with what each room holds, in docs/architecture.md.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("numba_cache",),
    ("schema", "io", "display", "compiled"),
    ("description",),
    ("modes",),
    ("equations",),
    ("reduction",),
    ("inputs",),
    ("outputs",),
    ("plots",),
    ("simulation",),
    ("analysis",),
    ("control",),
    ("scenario",),
    ("measurements",),
    ("studies", "sweep", "validation", "envs"),
    ("report", "animate"),
    ("cli", "main", "precompile"),
)
RANK = {room: rank for rank, row in enumerate(LAYERS) for room in row}


def _room(module: str) -> str:
    """flexarm.equations.kernel -> equations; flexarm.cli -> cli."""
    return module.split(".")[1]


def _imports(path: Path) -> list[tuple[str, int]]:
    """(imported flexarm module, line) of every import in ``path`` outside ``if TYPE_CHECKING:`` blocks."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    package = parts[:-1]  # the package a relative import starts from (an __init__'s own package too)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    out = []
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("flexarm"):
                continue
            targets = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            out += [(t, node.lineno) for t in targets]
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith("flexarm.")]
    return out


SOURCES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def test_every_room_has_a_layer():
    rooms = {(p.relative_to(PACKAGE).parts[0]).removesuffix(".py") for p in SOURCES}
    assert rooms - {"__main__"} <= set(RANK), sorted(rooms - set(RANK))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_go_down_the_layers(path: Path):
    here = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    wrong = []
    for target, line in _imports(path):
        if target.count(".") == 0:
            continue  # "from flexarm import __version__"-style: the package root holds only names
        there = _room(target)
        if there in ("__version__",) or there == here:
            continue
        if RANK[there] >= RANK[here]:
            wrong.append(f"{path.relative_to(PACKAGE)}:{line} imports {target} ({there} is not below {here})")
    assert not wrong, "\n".join(wrong)


def test_the_command_line_starts_without_the_numerical_layers():
    """``flexarm --help`` parses its arguments before numba, SciPy or matplotlib are imported."""
    import subprocess
    import sys

    code = ("import sys; import flexarm.cli; "
            "print(','.join(m for m in ('numba', 'scipy', 'matplotlib', 'dask', 'numpy') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == ""


def test_the_registry_names_every_reductor_and_method():
    """The option lists the validators read (flexarm.schema) are the ones the code dispatches on."""
    from flexarm import schema
    from flexarm.reduction import REDUCTORS
    from flexarm.simulation import integrators
    from flexarm.simulation.simulate import METHODS

    assert set(schema.REDUCTION_METHODS) == {"full", *REDUCTORS}
    assert integrators.METHODS == schema.COMPILED_METHODS
    assert METHODS == ("auto",) + schema.COMPILED_METHODS + schema.SCIPY_METHODS
    assert schema.section("reduction").key("method").choices == schema.REDUCTION_METHODS


def test_the_registry_names_every_sensor_type():
    from flexarm import schema
    from flexarm.outputs.sensors import SENSOR_TYPES

    assert schema.SENSOR_KINDS == tuple(SENSOR_TYPES)
