"""Results to files: xarray Datasets, NetCDF and CSV, written atomically."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .simulation.simulate import SimulationResult

__all__ = ["atomic_path", "result_to_dataset", "write_netcdf", "write_csv", "csv_columns"]


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one rename.

    On an error or interrupt the temporary file is removed and an existing ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def csv_columns(result: "SimulationResult") -> dict[str, np.ndarray]:
    """The CSV/NetCDF variables: t, theta_i, omega_i, tau_i, w_tip_j, e_j_k (1-based indices)."""
    cols: dict[str, np.ndarray] = {"t": result.t}
    n = result.model.n_joints
    th, om = result.theta, result.omega
    for i in range(n):
        cols[f"theta_{i + 1}"] = th[i]
    for i in range(n):
        cols[f"omega_{i + 1}"] = om[i]
    for i in range(n):
        cols[f"tau_{i + 1}"] = result.tau[i]
    for j in result.flexible_links:
        cols[f"w_tip_{j}"] = result.tip_deflection(j)
    q = result.q
    for j in result.flexible_links:
        e = result.physical.modal(q, j)
        for k in range(e.shape[1]):
            cols[f"e_{j}_{k + 1}"] = e[:, k]
    return cols


_UNITS = {"t": "s", "theta": "rad", "omega": "rad/s", "tau": "N m", "w_tip": "m", "e": "modal (kg^0.5 m)"}


def result_to_dataset(result: "SimulationResult"):
    """An :class:`xarray.Dataset` of the result's variables on dimension ``t``, with units."""
    import xarray as xr

    cols = csv_columns(result)
    data = {}
    for name, values in cols.items():
        if name == "t":
            continue
        stem = name.split("_")[0] if not name.startswith("w_tip") else "w_tip"
        data[name] = ("t", np.asarray(values), {"units": _UNITS.get(stem, "")})
    ds = xr.Dataset(data, coords={"t": ("t", result.t, {"units": "s"})})
    ds["work_in"] = ("t", result.work_in, {"units": "J", "long_name": "input work ∫τ·θ̇ dt"})
    ds["dissipated"] = ("t", result.dissipated, {"units": "J", "long_name": "damping loss ∫q̇ᵀDq̇ dt"})
    ds.attrs.update(
        {
            "model": result.model.describe(),
            "method": result.method,
            "success": int(result.success),
            "message": result.message,
            "nfev": result.nfev,
            "max_deflection_ratio": result.max_deflection_ratio,
        }
    )
    for k, v in result.attrs.items():
        ds.attrs[k] = v if isinstance(v, (str, int, float)) else json.dumps(v, default=str)
    return ds


def write_netcdf(result: "SimulationResult", path: str | os.PathLike, **attrs) -> Path:
    """Write the result to NetCDF (scipy engine, NetCDF3) atomically; extra ``attrs`` are stored too."""
    ds = result_to_dataset(result)
    for k, v in attrs.items():
        ds.attrs[k] = v if isinstance(v, (str, int, float)) else json.dumps(v, default=str)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="scipy")
    return Path(path)


def write_csv(result: "SimulationResult", path: str | os.PathLike) -> Path:
    """Write the CSV columns atomically."""
    cols = csv_columns(result)
    names = list(cols)
    data = np.column_stack([cols[n] for n in names]) if result.t.size else np.zeros((0, len(names)))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for row in data:
                w.writerow([f"{v:.12g}" for v in row])
    return Path(path)
