"""Logs made by flexarm itself at known parameters: the rig's sensors with their noise and quantization.

A synthetic log is what :func:`~flexarm.measurements.identify.identify` is tested and benchmarked on
(``benchmarks/ident_coverage.py``), and what a user can plan an experiment with: how well would this
pulse, these gauges and these encoders determine EI and the payload?

- **Encoders** with ``counts_per_rev`` read counts zeroed at t = 0, with the count grid at a random phase
  V ~ U(−½, ½) of a count h = 2π/counts_per_rev: reading = θ₀ + h (round((θ − θ₀)/h + V) − round(V)). The
  angle is the run's unquantized joint angle θ.
- **Every other sensor** gets white Gaussian noise of the σ given for its name or its type
  (e.g. ``{"strain": 0.2e-6}``); none when neither is given.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Mapping

import numpy as np

from .logs import Log

__all__ = ["synthetic_log", "write_log"]


def synthetic_log(scenario, noise: Mapping[str, float] | None = None, rng: np.random.Generator | int | None = None,
                  rtol: float = 1e-11, path: str | Path | None = None) -> Log:
    """A log of ``scenario``'s ``[[sensors]]`` at its output times (module notes), simulated at ``rtol``;
    written to ``path`` (CSV) too when given."""
    rng = np.random.default_rng(rng)
    noise = dict(noise or {})
    sc = dataclasses.replace(scenario, simulation=dataclasses.replace(scenario.simulation, rtol=rtol,
                                                                      atol=rtol * 1e-3))
    res = sc.run()
    cols = {}
    for s in scenario.sensors:
        if s.type == "encoder":
            theta = np.asarray(res.outputs[f"theta_{s.joint}"], dtype=float)
            if s.counts_per_rev:
                h = 2.0 * np.pi / s.counts_per_rev
                v = rng.uniform(-0.5, 0.5)
                cols[s.name] = theta[0] + h * (np.round((theta - theta[0]) / h + v) - np.round(v))
            else:
                cols[s.name] = theta.copy()
            continue
        for c in s.columns:
            sigma = float(noise.get(c, noise.get(s.name, noise.get(s.type, 0.0))))
            y = np.asarray(res.outputs[c], dtype=float)
            cols[c] = y + (rng.normal(0.0, sigma, y.size) if sigma > 0 else 0.0)
    log = Log(path=str(path) if path is not None else f"<synthetic log of {scenario.name}>", t=res.t.copy(),
              columns=cols, dropped={c: 0 for c in cols})
    if path is not None:
        write_log(path, log)
    return log


def write_log(path: str | Path, log: Log) -> Path:
    """Write ``log`` as a CSV (``t`` and its columns, 17 significant digits), atomically."""
    from ..io import atomic_path

    names = ["t", *log.columns]
    data = np.column_stack([log.t, *log.columns.values()])
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(",".join(names) + "\n")
            for row in data:
                fh.write(",".join("" if not np.isfinite(v) else f"{v:.17g}" for v in row) + "\n")
    return Path(path)
