"""The suite's order: the longest files first, so that the two workers of ``make test`` (pytest-xdist, one file
to a worker) finish together rather than one of them running a long file alone at the end."""

from __future__ import annotations

#: the files that take longest (seconds of test time, one run on this 2-core machine), longest first; the
#: others follow in their own order
LONGEST_FIRST = (
    "test_compiled.py",  # 69
    "test_identify.py",  # 44
    "test_sweep.py",  # 43
    "test_peer.py",  # 41
    "test_measurements.py",  # 39
    "test_runs.py",  # 37
    "test_symbolic.py",  # 30
    "test_identify_peer.py",  # 26
    "test_dynamics.py",  # 22
    "test_figures.py",  # 16
    "test_reduction.py",  # 16
    "test_by_ref.py",  # 15
)


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file keeps its own order
