"""The suite's order: the longest files first, so that the two workers of ``make test`` (pytest-xdist, one file
to a worker) finish together rather than one of them running a long file alone at the end."""

from __future__ import annotations

#: the files that take longest (seconds of test time, one run on this 2-core machine), longest first; the
#: others follow in their own order
LONGEST_FIRST = (
    "test_compiled.py",  # 115
    "test_identify.py",  # 67
    "test_peer.py",  # 67
    "test_symbolic.py",  # 61
    "test_identify_peer.py",  # 57
    "test_measurements.py",  # 57
    "test_runs.py",  # 47
    "test_sweep.py",  # 45
    "test_dynamics.py",  # 30
    "test_reduction.py",  # 18
    "test_figures.py",  # 16
)


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file keeps its own order
