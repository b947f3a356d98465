"""When numba's on-disk cache of flexarm's compiled functions is fresh: when none of the sources they are built
from has changed, not only the file that defines each one.

numba keys a function's cache entry by the contents of the file that defines it. But a compiled function's
cached machine code also holds what it took from other files when it was compiled: the functions it inlines
(``inline="always"``) or links, and the constants and named-tuple layouts it reads. Edit
``equations/kernel.py``'s Cholesky substitution, and the integration loop of ``simulation/integrators.py``
loads its old code from the cache, with the old substitution inlined, and gives the old results to the bit.

So flexarm's functions are cached under a stamp of every module in :data:`COMPILED_SOURCES` as well as their
own file: an edit of any of them makes every entry stale, and each function is compiled again when it is next
needed (``python -m flexarm.precompile`` compiles them all at once, on every core). An installed flexarm
never changes its sources, so its cache stays valid until it is upgraded. This is numba's own cache locator
for each function, with the stamp widened; numba's other checks (its version, the function's types, the
processor) are unchanged.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

__all__ = ["COMPILED_SOURCES", "sources_stamp"]

#: flexarm's modules that its compiled functions are built from: those that define functions cached by numba
#: (``cache=True``) and every flexarm module these import at their top, transitively (``tests/test_numba_cache.py``
#: checks the list against the sources).
COMPILED_SOURCES = (
    "analysis.linear", "compiled", "control.design", "control.mpc", "description", "equations.dynamics",
    "equations.kernel", "equations.model", "inputs.expr", "inputs.feedback", "inputs.laws", "inputs.torques",
    "modes.beam", "modes.loads", "numba_cache", "outputs", "outputs.kinematics", "outputs.sensors",
    "outputs.signals", "schema", "simulation.integrators",
)

PACKAGE = Path(__file__).resolve().parent


def source_file(module: str, root: Path = PACKAGE) -> Path:
    """The file of flexarm's ``module`` (dotted, relative to the package) under the package folder ``root``."""
    path = root.joinpath(*module.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


@functools.cache
def sources_stamp(root: Path = PACKAGE) -> str:
    """A digest of the contents of :data:`COMPILED_SOURCES` under ``root`` (once per process)."""
    digest = hashlib.sha256()
    for module in COMPILED_SOURCES:
        digest.update(module.encode() + b"\0" + source_file(module, root).read_bytes() + b"\0")
    return digest.hexdigest()


def _install() -> None:
    """Put :class:`_Locator` first among numba's cache locators (once). It must run before the first of flexarm's
    compiled functions is decorated, where numba picks each function's locator: :mod:`flexarm.compiled`, which every
    module with compiled functions imports first, imports this module."""
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl")

    class _Locator(caching._CacheLocator):
        """numba's own locator for a function defined in flexarm's package, with :func:`sources_stamp` added to its
        source stamp."""

        def __init__(self, inner):
            self._inner = inner

        def ensure_cache_path(self):
            self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), sources_stamp())

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().relative_to(PACKAGE)
            except ValueError:  # (not flexarm's: numba's own locators)
                return None
            for other in impl._locator_classes:
                if other is not cls and not getattr(other, "_flexarm", False):
                    inner = other.from_function(py_func, py_file)
                    if inner is not None:
                        return cls(inner)
            return None

    _Locator._flexarm = True
    classes = impl._locator_classes
    if not any(getattr(c, "_flexarm", False) for c in classes):
        classes.insert(0, _Locator)


_install()
