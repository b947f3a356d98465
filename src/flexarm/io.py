"""Results to files: xarray Datasets, NetCDF and CSV, written atomically."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Iterator


if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from .simulation.simulate import SimulationResult

__all__ = ["atomic_path", "write_netcdf", "write_csv", "write_json", "csv_columns",
           "run_record", "sidecar_path", "check_output_path", "check_output_directory", "EXTENSIONS"]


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


#: extensions each kind of output file takes.
EXTENSIONS = {"netcdf": (".nc",), "csv": (".csv",), "png": (".png",), "animation": (".gif", ".mp4"),
              "toml": (".toml",), "json": (".json",), "text": (".tex", ".txt")}


def check_output_path(path: str | os.PathLike, kind: str, option: str, record: bool = False) -> Path:
    """Check, before any work, that ``path`` can be written: known extension, existing writable directory, and
    with ``record`` its run record beside it (``<file>.csv.json``, :func:`sidecar_path`).

    Raises ``ValueError`` with one line naming ``option`` and the user's path.
    """
    p = Path(path)
    allowed = EXTENSIONS[kind]
    if p.suffix.lower() not in allowed:
        raise ValueError(f"{option} {str(path)!r}: the extension must be {' or '.join(allowed)}")
    if p.is_dir():
        raise ValueError(f"{option} {str(path)!r}: exists and is a directory; give a file's name")
    if record and sidecar_path(p).is_dir():
        raise ValueError(f"{option} {str(path)!r}: its run record {str(sidecar_path(p))!r} exists and is a directory")
    return _check_directory(p.parent if str(p.parent) else Path("."), option, path)


def check_output_directory(path: str | os.PathLike, option: str, parents: bool = False) -> Path:
    """Check that directory ``path`` exists and is writable, or can be created in an existing writable parent
    (with ``parents``: under its nearest existing ancestor, the missing levels made as the writer makes them)."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ValueError(f"{option} {str(path)!r}: exists and is not a directory")
        return _check_directory(p, option, path)
    parent = p.parent if str(p.parent) else Path(".")
    if parents:
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
    _check_directory(parent, option, path)
    return p


def _check_directory(d: Path, option: str, path) -> Path:
    if not d.exists():
        raise ValueError(f"{option} {str(path)!r}: the directory {str(d)!r} does not exist")
    if not d.is_dir():
        raise ValueError(f"{option} {str(path)!r}: {str(d)!r} is not a directory")
    if not os.access(d, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {str(path)!r}: the directory {str(d)!r} is not writable")
    # the permission bits do not tell everything (root, /proc, a read-only mount): make and remove a file there,
    # as the atomic write will
    try:
        fd, probe = tempfile.mkstemp(dir=d, prefix=".flexarm-check-")
    except OSError as exc:
        raise ValueError(f"{option} {str(path)!r}: no file can be written in {str(d)!r} "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    return Path(path)


def csv_columns(result: "SimulationResult") -> dict[str, np.ndarray]:
    """The CSV/NetCDF columns: ``t`` and every output of the run (docs/outputs.md), in order."""
    return {"t": result.t, **result.outputs}


def run_record(result: "SimulationResult", **extra) -> dict:
    """The outcome and settings of a run, and each column's unit and meaning (the CSV's sidecar)."""
    record = {
        "success": bool(result.success),
        "status": int(result.status),
        "message": result.message,
        "interrupted": bool(result.interrupted),
        "t_reached": float(result.t[-1]) if result.t.size else None,
        "model": result.model.describe(),
        "method": result.method,
        "nfev": int(result.nfev),
        "wall_time_s": float(result.wall_time),
        "max_deflection_ratio": float(result.max_deflection_ratio),
        "warnings": list(result.warnings),
        "attrs": {k: v for k, v in result.attrs.items()},
        "columns": {"t": {"unit": "s", "description": "output time"},
                    **{s.name: {"unit": s.unit, "description": s.description} for s in result.signals}},
    }
    record.update(extra)
    return record


def write_netcdf(result: "SimulationResult", path: str | os.PathLike, **attrs) -> Path:
    """Write the result to NetCDF (scipy engine, NetCDF3) atomically; extra ``attrs`` are stored too."""
    ds = result.to_xarray()
    for k, v in attrs.items():
        ds.attrs[k] = v if isinstance(v, (str, int, float)) else json.dumps(v, default=json_default)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="scipy")
    return Path(path)


def sidecar_path(path: str | os.PathLike) -> Path:
    """``run.csv`` → ``run.csv.json``: the run record beside a CSV file."""
    p = Path(path)
    return p.with_name(p.name + ".json")


def write_csv(result: "SimulationResult", path: str | os.PathLike, **extra) -> Path:
    """Write the columns (one plain header line) and, beside them, the run record ``<path>.json``, atomically."""
    cols = csv_columns(result)
    names = list(cols)
    import numpy as np

    data = np.column_stack([cols[n] for n in names]) if result.t.size else np.zeros((0, len(names)))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for row in data:
                w.writerow([f"{v:.12g}" for v in row])
    write_json(run_record(result, **extra), sidecar_path(path))
    return Path(path)


def json_default(obj):
    """``json.dumps``'s ``default``: NumPy arrays and scalars as lists and numbers, anything else as its text."""
    import numpy as np

    if isinstance(obj, (np.ndarray, np.generic)):
        return obj.tolist()
    return str(obj)


def write_json(obj, path: str | os.PathLike) -> Path:
    """Write ``obj`` as indented JSON atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=json_default, ensure_ascii=False) + "\n")
    return Path(path)
