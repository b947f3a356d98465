"""numba's cache of flexarm's compiled functions goes stale with any source they are built from, not only their own
file (an edit of the kernel must not leave the integrators' cached code, which inlines it, in use)."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

from flexarm import numba_cache
from flexarm.equations import kernel
from flexarm.numba_cache import COMPILED_SOURCES, PACKAGE, source_file, sources_stamp
from flexarm.simulation import integrators


def _module_of(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _exists(module: str) -> bool:
    return bool(module) and source_file(module).is_file()


def _top_statements(body):
    """A module's statements run at import: its body, and the bodies of top-level ``if`` (not ``if TYPE_CHECKING``)
    and ``try`` blocks."""
    for node in body:
        yield node
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from _top_statements(node.orelse)
        elif isinstance(node, ast.If):
            yield from _top_statements(node.body + node.orelse)
        elif isinstance(node, ast.Try):
            yield from _top_statements(node.body + node.orelse + node.finalbody
                                       + [s for h in node.handlers for s in h.body])


def _imports(module: str) -> set[str]:
    """The flexarm modules that ``module`` imports at its top (``from .x import y``: module ``x.y`` where that is a
    module, else ``x``)."""
    path = source_file(module)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found = set()
    for node in _top_statements(ast.parse(path.read_text()).body):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1] + (node.module.split(".") if node.module else [])
            elif node.module and node.module.split(".")[0] == "flexarm":
                base = node.module.split(".")[1:]
            else:
                continue
            for alias in node.names:
                sub = ".".join([*base, alias.name])
                found.add(sub if _exists(sub) else ".".join(base))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "flexarm":
                    found.add(".".join(alias.name.split(".")[1:]))
    return {m for m in found if _exists(m)}


def test_compiled_sources_are_the_closure_of_the_cached_modules():
    """Every module defining a cached compiled function, and every flexarm module these import at their top,
    transitively, is in the stamp; and nothing else (an edit of the CLI or the plots keeps the cache)."""
    cached = {_module_of(p) for p in PACKAGE.rglob("*.py") if "cache=True" in p.read_text()}
    cached.discard("numba_cache")  # (its docstring says cache=True; it is in the closure through compiled)
    assert {"equations.kernel", "equations.dynamics", "simulation.integrators", "inputs.laws"} <= cached
    closure, todo = set(), list(cached)
    while todo:
        m = todo.pop()
        if m not in closure:
            closure.add(m)
            todo.extend(_imports(m))
    assert closure == set(COMPILED_SOURCES)
    assert "cli" not in closure and "plots" not in closure


def test_flexarm_functions_are_cached_under_the_sources_stamp():
    """A compiled function's cache locator is flexarm's, whose source stamp holds the stamp of all the sources."""
    for dispatcher in (kernel.forces, integrators.advance):
        locator = dispatcher._cache._impl.locator
        assert getattr(locator, "_flexarm", False)
        stamp = locator.get_source_stamp()
        assert stamp[1] == sources_stamp() and len(stamp[1]) == 64
        assert stamp[0] == locator._inner.get_source_stamp()  # numba's own (the file's time and size) as well
    # numba's locators are left for functions outside flexarm's package
    assert numba_cache._install() is None
    assert sum(getattr(c, "_flexarm", False) for c in kernel.forces._cache._impl._locator_classes) == 1


def test_an_edit_of_any_compiled_source_changes_the_stamp(tmp_path):
    """On a copy of the sources: editing the kernel changes the stamp; editing a module outside them does not."""
    root = tmp_path / "flexarm"
    for module in COMPILED_SOURCES + ("cli",):
        dest = root / source_file(module).relative_to(PACKAGE)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source_file(module), dest)
    stamp = sources_stamp.__wrapped__
    before = stamp(root)
    assert before == sources_stamp()  # the same contents, the same stamp (it does not depend on the folder)
    (root / "cli.py").write_text((root / "cli.py").read_text() + "\n# an edit\n")
    assert stamp(root) == before
    kern = root / "equations" / "kernel.py"
    text = kern.read_text()
    assert "b[i] = s / L[i, i]" in text
    kern.write_text(text.replace("b[i] = s / L[i, i]", "b[i] = 1.001 * s / L[i, i]", 1))
    edited = stamp(root)
    assert edited != before
    kern.write_text(text)
    assert stamp(root) == before


def _cached_functions(path: Path) -> list[str]:
    """The functions of a file decorated with a ``cache=True`` numba decorator (code, not text in strings)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef):
            for dec in node.decorator_list:
                if isinstance(dec, ast.Call) and any(k.arg == "cache" and isinstance(k.value, ast.Constant)
                                                     and k.value.value is True for k in dec.keywords):
                    out.append(node.name)
    return out


def test_no_test_or_benchmark_caches_a_function_that_calls_flexarm():
    """numba keys the cache of a function outside the package by its own file: a test's cached function that calls
    flexarm's compiled code would keep calling the code of an older revision after an edit (a segmentation fault,
    seen in tests/test_laws.py). Outside the package, compiled functions are not cached."""
    root = PACKAGE.parents[1]
    found = {str(p.relative_to(root)): _cached_functions(p)
             for p in [*(root / "tests").glob("*.py"), *(root / "benchmarks").glob("*.py")]}
    assert {k: v for k, v in found.items() if v} == {}
    assert _cached_functions(source_file("equations.kernel"))  # (the check finds cached functions where they are)
