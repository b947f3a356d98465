"""The sweep: its specification, the case function the workers run, batches on disk, and the dataset."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import hashlib
import json
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import math

import numpy as np

from ..simulation.monitor import LINE_EVERY, StopSignals, progress_line

__all__ = ["SweepSpec", "SweepError", "SweepInterrupted", "METRICS", "CONTROL_METRICS", "run_sweep", "open", "parse_vary", "case_values",
           "closed_loop"]

#: metric → (unit, meaning). ``modes`` expands to ``f_<link>_<mode>`` (Hz) for every flexible link.
#: With a scenario's lqr/lqg ``[controller]`` the design is made once, on the nominal scenario, and every case runs
#: it in closed loop on its own plant (a robustness sweep); the run's metrics are then the closed loop's.
METRICS: dict[str, tuple[str, str]] = {
    "peak_tip": ("m", "largest |w_tip| of the last flexible link over the run"),
    "final_tip": ("m", "w_tip of the last flexible link at the end of the run"),
    "rms_tip": ("m", "RMS of w_tip of the last flexible link over the run"),
    "settling_time": ("s", "the last time |w_tip| exceeds 2 % of its peak, from the run's start (nan when it "
                      "still does at the end); with [controller]: the joints' step "
                      "settling time (2 %), the largest (nan when a joint has not settled)"),
    "final_theta": ("rad", "angle of the last joint at the end of the run"),
    "f1": ("Hz", "first flexible frequency of the linear model at the initial joint angles, free joints"),
    "modes": ("Hz", "f_<link>_<mode>: frequencies of each flexible link with its tip load at the initial angles"),
    "stable": ("1", "[controller]: 1 when the nominal design's closed loop on the case's plant, linearized at the "
               "target, has every pole in the left half-plane (a sampled design: the sampled loop, every pole inside "
               "the unit circle), else 0"),
    "overshoot": ("%", "[controller]: the joints' step overshoot, the largest"),
    "vibration_settling": ("s", "[controller]: the time after the start from which the last flexible link's tip "
                           "vibration stays within 2 % of its peak (nan when it has not by the run's end)"),
}
_SIMULATED = ("peak_tip", "final_tip", "rms_tip", "settling_time", "final_theta", "overshoot", "vibration_settling")
#: metrics that need a scenario with an lqr/lqg [controller].
CONTROL_METRICS = ("stable", "overshoot", "vibration_settling")


class SweepError(ValueError):
    """A bad sweep specification, or a store that belongs to another sweep."""


class SweepInterrupted(Exception):
    """Ctrl-C (or a signal the caller's ``stop`` caught) stopped a sweep; the finished batches are kept."""

    def __init__(self, kept: int, total: int, partial: Path) -> None:
        self.kept, self.total, self.partial = kept, total, partial
        super().__init__(f"interrupted: {kept} of {total} cases are kept in {partial}; the same command resumes "
                         "from there")


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep: parameter names, the case values (n_cases × n_params), the metrics, and the layout.

    ``grid``: the axes of a full grid (then the cases are its points in C order), or None for a sample.
    ``case_time_limit``: seconds of wall time for each case's run, past which the case is recorded as failed
    (None: no limit; a limit is part of the digest, since it decides which cases fail).
    """

    names: tuple[str, ...]
    values: np.ndarray
    metrics: tuple[str, ...]
    grid: tuple[np.ndarray, ...] | None = None
    sampling: str = "grid"
    batch: int = 64
    info: dict[str, Any] = field(default_factory=dict)
    case_time_limit: float | None = None

    @property
    def n_cases(self) -> int:
        return int(self.values.shape[0])

    def digest(self, scenario_text: str) -> str:
        """A hash of everything that decides the results (the batch size excluded)."""
        h = hashlib.sha256()
        h.update(scenario_text.encode())
        h.update(json.dumps([list(self.names), list(self.metrics), self.sampling]).encode())
        h.update(np.ascontiguousarray(self.values, dtype=float).tobytes())
        if self.case_time_limit is not None:  # (a case past it fails: another limit is another sweep)
            h.update(f"case_time_limit={float(self.case_time_limit)!r}".encode())
        return h.hexdigest()


#: how long a sweep waits for a ``--scheduler`` to answer (s)
SCHEDULER_TIMEOUT = 10.0

#: the most cases a sweep takes (10⁷: about 3 days at 40 cases/s, and 80 MB of its store a metric)
MAX_CASES = 10_000_000


def parse_vary(text: str) -> tuple[str, np.ndarray]:
    """``name=start:stop:count`` (linspace) or ``name=v1,v2,…``."""
    name, sep, rng = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise SweepError(f"--vary {text!r} is not allowed; expected name=start:stop:count or name=v1,v2,...")
    try:
        if ":" in rng:
            a, b, n = rng.split(":")
            count = int(n)
            if not 1 <= count <= MAX_CASES:
                raise ValueError
            with np.errstate(all="ignore"):  # (an infinite end or span is refused below, without numpy's warnings)
                vals = np.linspace(float(a), float(b), count)
        else:
            vals = np.array([float(v) for v in rng.split(",")])
    except ValueError:
        raise SweepError(f"--vary {text!r} is not allowed; expected name=start:stop:count (1 <= count <= "
                         f"{MAX_CASES:,}) or name=v1,v2,...") from None
    if not np.all(np.isfinite(vals)):
        raise SweepError(f"--vary {text!r}: the values must be finite")
    if ":" in rng and vals.size == 1 and float(a) != float(b):
        raise SweepError(f"--vary {text!r}: a range of count 1 between two values is ambiguous (it would keep the "
                         "start alone); give a count >= 2, or start:start:1 for one value")
    if np.unique(vals).size != vals.size:
        shown = ", ".join(f"{v:g}" for v in vals[:6]) + (", …" if vals.size > 6 else "")
        raise SweepError(f"--vary {text!r}: the values repeat ({shown}); a grid's axis takes each value once")
    return name, vals


def case_values(axes: Sequence[np.ndarray], sample: str | None = None, seed: int = 0) -> tuple[np.ndarray, str]:
    """The cases: the C-order grid of ``axes``, or ``lhs:N``, a seeded Latin hypercube over their ranges."""
    if sample is None:
        total = math.prod(a.size for a in axes)
        if total > MAX_CASES:
            raise SweepError(f"--vary: the grid has {total:,} cases; at most {MAX_CASES:,} (fewer values, or "
                             "--sample lhs:N)")
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([m.ravel() for m in mesh]), "grid"
    kind, _, n = sample.partition(":")
    if kind != "lhs" or not n.isdigit() or not 1 <= int(n) <= MAX_CASES:
        raise SweepError(f"--sample {sample!r} is not allowed; expected lhs:N (1 <= N <= {MAX_CASES:,})")
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=len(axes), seed=seed).random(int(n))
    lo = np.array([float(np.min(a)) for a in axes])
    hi = np.array([float(np.max(a)) for a in axes])
    return lo + u * (hi - lo), f"lhs:{n}:seed={seed}"


# ====================================================================== on the workers


@functools.lru_cache(maxsize=4)
def _scenario(text: str, base_dir: str, name: str):
    from ..description import Arm
    from ..scenario import Scenario

    import tomllib

    data = tomllib.loads(text)
    return Scenario.from_dict(data, base_dir=Path(base_dir), name=name, arm=Arm.from_dict(data["arm"]))


def apply(scenario, names: Sequence[str], values: Sequence[float]):
    """The scenario with ``link<i>.<field>``, ``arm.gravity`` and ``initial.theta_<i>`` set to ``values``."""
    from ..measurements.identify import parse_parameters, scenario_with

    arm_names, arm_values, theta = [], [], {}
    for n, v in zip(names, values):
        if n.startswith("initial.theta_"):
            theta[int(n.rsplit("_", 1)[1]) - 1] = float(v)
        else:
            arm_names.append(n)
            arm_values.append(v)
    params = parse_parameters(arm_names, scenario.arm, option="--vary", start_required=False) if arm_names else []
    sc = scenario_with(scenario, params, arm_values) if arm_names else scenario
    if theta:
        th = list(sc.initial.get("theta") or [0.0] * sc.arm.n_links)
        for i, v in theta.items():
            th[i] = v
        sc = dataclasses.replace(sc, initial={**sc.initial, "theta": th})
    return sc


def metric_names(scenario, metrics: Sequence[str]) -> list[str]:
    """The variables the metrics give (``modes`` expanded)."""
    out = []
    for m in metrics:
        if m == "modes":
            out += [f"f_{j + 1}_{k + 1}" for j in scenario.arm.flexible_indices
                    for k in range(scenario.arm.links[j].modes)]
        else:
            out.append(m)
    return out


@functools.lru_cache(maxsize=4)
def _nominal_design(text: str, base_dir: str, name: str):
    from ..control.experiment import make_design

    return make_design(_scenario(text, base_dir, name))


def closed_loop(scenario) -> bool:
    """Whether the sweep of ``scenario`` is a robustness sweep (an lqr/lqg [controller])."""
    return scenario.controller is not None and scenario.controller.type in ("lqr", "lqg")


def _evaluate_closed_loop(scenario, metrics: Sequence[str], design, time_limit: float | None = None
                          ) -> dict[str, float]:
    """The metrics of one case of a robustness sweep: the nominal ``design`` on the case's plant."""
    from ..control.experiment import linear_stability_margin, run_controller
    from ..equations.model import Model

    out: dict[str, float] = {}
    cs = dataclasses.replace(scenario.controller, compare_pd=False)
    sc = dataclasses.replace(scenario, controller=cs)
    plant = None
    if any(m in _SIMULATED for m in metrics):
        rep = run_controller(sc, design=design, energies=False, time_limit=time_limit)
        res = rep.result
        plant = res.model
        if not res.success:
            raise RuntimeError(res.message)
        joints = [v for k, v in rep.metrics.items() if k.startswith("joint_")]
        nan = float("nan")
        j = res.flexible_links[-1]
        w = res.tip_deflection(j)
        tip = rep.metrics[f"tip_{j}"]
        vals = {"peak_tip": tip["peak_m"], "final_tip": float(w[-1]), "rms_tip": float(np.sqrt(np.mean(w**2))),
                "settling_time": max((nan if v["settling_time"] is None else v["settling_time"] for v in joints),
                                     default=nan),
                "overshoot": max((nan if v["overshoot_percent"] is None else v["overshoot_percent"] for v in joints),
                                 default=nan),
                "vibration_settling": nan if tip["vibration_settling_time_s"] is None else tip["vibration_settling_time_s"],
                "final_theta": float(res.theta[-1][-1])}
        out.update({m: vals[m] for m in metrics if m in vals})
    if "stable" in metrics:
        if plant is None:  # (the closed loop's own plant when it ran)
            plant = Model(sc.arm.with_modes(cs.plant_modes) if cs.plant_modes else sc.arm)
        margin = linear_stability_margin(plant, design, cs.target, outputs=sc.output_map(plant),
                                         sample_time=design.sample_time if design.sample_time > 0 else cs.sample_time,
                                         method=design.method)
        out["stable"] = 1.0 if margin < 0 else 0.0
    return out


def evaluate(scenario, metrics: Sequence[str], design=None, time_limit: float | None = None) -> dict[str, float]:
    """The metrics of one case (with ``design``: the closed loop of a robustness sweep, its frequencies open-loop;
    ``time_limit``: seconds of wall time for its run, past which it fails)."""
    out: dict[str, float] = {}
    theta = np.asarray(scenario.initial.get("theta") or [0.0] * scenario.arm.n_links, dtype=float)
    if design is not None:
        out.update(_evaluate_closed_loop(scenario, metrics, design, time_limit))
        metrics = [m for m in metrics if m not in _SIMULATED and m != "stable"]
    if not metrics:  # (a robustness sweep's metrics are the closed loop's)
        return out
    model = scenario.model()
    if any(m in _SIMULATED for m in metrics):
        res = scenario.run(energies=False, model=model, time_limit=time_limit)
        if not res.success:
            raise RuntimeError(res.message)
        j = res.flexible_links[-1]
        w = res.tip_deflection(j)
        peak = float(np.max(np.abs(w)))
        over = np.flatnonzero(np.abs(w) > 0.02 * peak)
        vals = {"peak_tip": peak, "final_tip": float(w[-1]), "rms_tip": float(np.sqrt(np.mean(w**2))),
                # from the run's start; nan while the tip is still beyond 2 % at the end (not settled)
                "settling_time": (float(res.t[over[-1]] - res.t[0]) if over.size and over[-1] < w.size - 1
                                  else math.nan if over.size else 0.0),
                "final_theta": float(res.theta[-1][-1])}
        out.update({m: vals[m] for m in metrics if m in vals})
    if "f1" in metrics:
        from ..analysis import natural_frequencies

        f = natural_frequencies(model, theta)
        out["f1"] = float(f[0]) if f.size else float("nan")
    if "modes" in metrics:
        from ..modes.loads import link_modes

        for j, bm in link_modes(scenario.arm, theta).items():
            for k, fk in enumerate(bm.frequency_hz):
                out[f"f_{j + 1}_{k + 1}"] = float(fk)
    return out


def run_batch(text: str, base_dir: str, name: str, names: Sequence[str], metrics: Sequence[str],
              first: int, values: np.ndarray, time_limit: float | None = None) -> dict[str, Any]:
    """Run cases ``first … first + len(values) − 1`` on a worker: metric values, status, failure messages
    (``time_limit``: seconds of wall time for each case's run; one that runs past them is a failed case)."""
    base = _scenario(text, base_dir, name)
    design = _nominal_design(text, base_dir, name) if closed_loop(base) else None
    cols = metric_names(base, metrics)
    data = np.full((len(values), len(cols)), np.nan)
    status = np.zeros(len(values), dtype=np.int8)
    messages: dict[int, str] = {}
    for k, row in enumerate(values):
        try:
            got = evaluate(apply(base, names, row), metrics, design, time_limit)
            data[k] = [got.get(c, np.nan) for c in cols]
        except Exception as exc:  # noqa: BLE001 - a failing case is recorded, the sweep goes on
            status[k] = 1
            messages[first + k] = " ".join(str(exc).split()) or type(exc).__name__
    return {"first": first, "data": data, "status": status, "messages": messages, "columns": cols}


# ====================================================================== the driver


class _Progress:
    """Cases done, with rate and ETA: a bar in a terminal, a line every 5 s otherwise."""

    def __init__(self, total: int, done: int, on: bool) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.start = self.last = time.monotonic()
        self.bar = None
        self.on = on
        if on and sys.stderr.isatty():
            from rich.progress import Progress

            self.bar = Progress(transient=True)
            self.task = self.bar.add_task("sweep", total=total, completed=done)
            self.bar.start()

    def update(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(self.task, completed=self.done)
        elif self.on:
            now = time.monotonic()
            if now - self.last >= LINE_EVERY or self.done == self.total:
                self.last = now
                rate = (self.done - self.start_done) / max(now - self.start, 1e-9)
                eta = f"ETA {(self.total - self.done) / rate:.0f} s" if rate > 0 else "no case landed yet"
                progress_line(f"sweep: {self.done}/{self.total} cases, {rate:.1f} cases/s, {eta} "
                              f"({now - self.start:.0f} s)")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@contextlib.contextmanager
def _quiet_dask():
    """Dask's own shutdown lines (a nanny's warnings when its worker is stopped) are not the user's business."""
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


def _silence_dask_logs() -> None:
    """Run on a sweep's own workers before they are closed: :func:`_quiet_dask` for their processes."""
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


#: seconds between two looks at a sweep's stop event while it waits for batches.
STOP_POLL = 0.05


#: the ``status`` variable of a sweep's dataset
STATUS_TEXT = "0 done, 1 failed (attrs['failures']), -1 not run yet (a partial store)"


def _partial(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def check_spec(scenario, spec: SweepSpec, option: str = "names", metrics_option: str = "metrics",
               limit_option: str = "case_time_limit") -> None:
    """Refuse, before any case runs, a sweep that cannot give its metrics: unknown metrics (or closed-loop ones
    without an lqr/lqg ``[controller]``), values of another shape than the names, an unknown parameter, or a value
    outside its field's allowed range, a case time limit that is not a positive time; ``option``, ``metrics_option``
    and ``limit_option`` name the parameters, the metrics and the limit in the messages (the CLI's ``--vary``,
    ``--metrics`` and ``--case-time-limit``)."""
    from ..measurements.identify import parse_parameters

    bad = [m for m in spec.metrics if m not in METRICS]
    if bad or not spec.metrics:
        raise SweepError(f"{metrics_option} {list(spec.metrics)!r} are not allowed; expected some of "
                         f"{', '.join(METRICS)}")
    if not closed_loop(scenario) and any(m in CONTROL_METRICS for m in spec.metrics):
        raise SweepError(f"{metrics_option} {', '.join(m for m in spec.metrics if m in CONTROL_METRICS)}: closed-loop "
                         "metrics need a scenario with an lqr or lqg [controller] (a robustness sweep)")
    if scenario.controller is not None and not closed_loop(scenario) and any(m in _SIMULATED for m in spec.metrics):
        raise SweepError(f"[controller] type = {scenario.controller.type!r}: a sweep runs an lqr or lqg design in "
                         "closed loop (a robustness sweep); a pd (shaped or not) or mpc controller it does not run (its cases "
                         "would be the arm without torques): sweep its plant with an [input], or use flexarm control "
                         "(f1 and modes, which need no run, it gives)")
    from ..simulation.simulate import SimulationError, check_time_limit

    try:  # (the runs' own check of a time limit, in the sweep's words)
        check_time_limit(spec.case_time_limit)
    except SimulationError:
        raise SweepError(f"{limit_option} {spec.case_time_limit!r} is not allowed; expected seconds > 0 (of wall "
                         "time)") from None
    twice = sorted({m for m in spec.names if list(spec.names).count(m) > 1})
    if twice:
        raise SweepError(f"{option}: a parameter is named twice ({', '.join(twice)}); give each once")
    values = np.asarray(spec.values)
    if values.ndim != 2 or values.shape[1] != len(spec.names) or not values.shape[0]:
        raise SweepError(f"values of shape {values.shape} are not allowed; expected (cases, {len(spec.names)}): one "
                         f"column per parameter {list(spec.names)}")
    if spec.grid is not None:  # the store labels the cases by the grid's axes: the values must be its C-order points
        axes = [np.asarray(a, dtype=float) for a in spec.grid]
        if len(axes) != len(spec.names) or math.prod(a.size for a in axes) != values.shape[0] or not np.array_equal(
                case_values(axes)[0], values):
            raise SweepError(f"grid: the values are not the C-order points of the grid's axes (sizes "
                             f"{[a.size for a in axes]}) over {list(spec.names)}; make them with case_values(grid)")
    n = scenario.arm.n_links
    for name in spec.names:
        if name.startswith("initial.theta_") and not (name[14:].isdigit() and 1 <= int(name[14:]) <= n):
            raise SweepError(f"{option} {name!r}: expected initial.theta_<joint>, joints 1..{n}")
    params = {p.name: p for p in parse_parameters([m for m in spec.names if not m.startswith("initial.theta_")],
                                                     scenario.arm, option=option, start_required=False,
                                                     also="initial.theta_<joint>")}
    for k, name in enumerate(spec.names):  # every value against the registry's range, before a worker starts
        if name in params:
            for v in sorted(set(values[:, k].tolist())):
                params[name].check(v, option)


def run_sweep(scenario_path: str | Path, spec: SweepSpec, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress: bool = False,
              stop: StopSignals | None = None) -> dict[str, Any]:
    """Run (or resume) the sweep; returns a summary. The dataset is written to ``out`` (Zarr) at the end.

    ``stop``: the caller's entered :class:`~flexarm.simulation.monitor.StopSignals` (the command line's catches
    SIGTERM too); once it is stopped the sweep ends at the next landing, keeps the finished batches and raises
    :class:`SweepInterrupted`. Without it, Ctrl-C in the main thread does the same.
    """
    from ..io import atomic_path

    scenario_path = Path(scenario_path)
    text = scenario_path.read_text()
    check_spec(_scenario(text, str(scenario_path.parent), scenario_path.stem), spec)
    out = Path(out)
    digest = spec.digest(text)
    part = _partial(out)
    meta = part / "sweep.json"
    if out.exists() and not part.exists():
        done = json.loads((out / "zarr.json").read_text()).get("attributes", {}).get("sweep_digest") \
            if (out / "zarr.json").exists() else None
        if done == digest:  # finished before: its failures are read from the store
            failed = int(np.count_nonzero(open(out)["status"].values))
            return {"cases": spec.n_cases, "computed": 0, "failed": failed, "resumed": True, "complete": True}
        raise SweepError(f"{out}: exists and holds another sweep (its scenario, parameters, values or metrics "
                         "differ); use another --out or delete it")
    if part.exists():
        old = json.loads(meta.read_text()) if meta.exists() else {}
        if old.get("digest") != digest:
            raise SweepError(f"{part}: a partial sweep of another scenario, parameter set or metrics; use another "
                             "--out or delete it")
    new_part = not part.exists()
    (part / "batches").mkdir(parents=True, exist_ok=True)
    with atomic_path(meta) as tmp:
        tmp.write_text(json.dumps({"digest": digest, "names": list(spec.names), "metrics": list(spec.metrics),
                                   "sampling": spec.sampling, "scenario_toml": text,
                                   "case_time_limit": spec.case_time_limit}))
    with atomic_path(part / "values.npz") as tmp:  # (for open(out, partial=True): the cases and the grid's axes)
        with tmp.open("wb") as fh:
            np.savez(fh, values=np.asarray(spec.values, dtype=float),
                     **{f"axis_{k}": np.asarray(a, dtype=float) for k, a in enumerate(spec.grid or ())})
    done = _kept(part, spec.n_cases)
    todo = [(i, min(i + spec.batch, spec.n_cases)) for i in range(0, spec.n_cases, spec.batch)
            if not np.all(done[i : min(i + spec.batch, spec.n_cases)])]
    resumed = bool(np.any(done))
    computed = 0
    if todo:
        with StopSignals((signal.SIGINT,)) if stop is None else contextlib.nullcontext(stop) as stops:
            try:
                computed, interrupted = _run_batches(text, scenario_path, spec, part, todo, int(done.sum()), workers,
                                                     scheduler, progress, stops)
            except SweepError:  # (no scheduler to connect to): a partial store this call made, still empty, goes
                if new_part and not any((part / "batches").iterdir()):
                    shutil.rmtree(part)
                raise
        if interrupted:  # (counted on disk: a batch may have landed between its write and the count)
            raise SweepInterrupted(int(_kept(part, spec.n_cases).sum()), spec.n_cases, part)
    ds = _assemble(spec, part, text, digest)
    tmp_out = out.with_name(out.name + ".tmp")
    if tmp_out.exists():
        shutil.rmtree(tmp_out)
    ds.to_zarr(tmp_out, mode="w", consolidated=False)
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp_out, out)
    shutil.rmtree(part)
    failed = int(np.count_nonzero(ds["status"].values))
    return {"cases": spec.n_cases, "computed": computed, "failed": failed, "resumed": resumed, "complete": True}


def _worker_environ() -> dict[str, Any]:
    """The environment Dask's nannies give the sweep's own workers: theirs (one BLAS thread each) without
    ``MALLOC_TRIM_THRESHOLD_``. Setting any of glibc's malloc variables turns off its adaptive mmap threshold,
    so every array above 128 kB is mapped and faulted in afresh. A case allocates many (the loop's buffers,
    the result): with the variable, 16 robustness cases took 10–15 % longer (docs/sweeps.md)."""
    import dask
    import distributed  # noqa: F401  (registers its configuration's defaults)

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return env


def _client(scheduler: str):
    """The sweep's own client of the scheduler at ``scheduler`` (not the process's default). distributed starts the
    client's event-loop thread and asserts that it ran within 10 s; on a machine busy enough to miss that (once,
    in a test run on two cores beside an in-process cluster) the client is made once more."""
    from distributed import Client

    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT, set_as_default=False)
    except AssertionError:  # (distributed.utils.LoopRunner: the loop thread did not start in time)
        pass
    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT, set_as_default=False)
    except AssertionError:
        raise OSError("the Dask client's event loop did not start within 10 s, twice (a busy machine)") from None


def _run_batches(text: str, scenario_path: Path, spec: SweepSpec, part: Path, todo, kept: int,
                 workers: int | None, scheduler: str | None, progress: bool,
                 stop: StopSignals) -> tuple[int, bool]:
    """The batches on Dask, each written to ``part`` as it lands (``kept`` cases were already there); returns
    (cases computed, interrupted). ``stop`` is looked at every ``STOP_POLL`` seconds between landings."""
    import dask
    from distributed import Client, LocalCluster, as_completed

    from ..io import atomic_path

    computed = 0
    if stop.stopped:
        return computed, True
    cluster = None
    if scheduler is None:
        # the workers are started with SIGINT ignored, which a process keeps across its start: a Ctrl-C at the
        # terminal, sent to the whole process group, then stops the sweep here (which closes them) and does not
        # interrupt each worker in the middle of a case with a traceback. Here it is also blocked meanwhile, so that
        # a Ctrl-C during the cluster's start (3–10 s) stays pending (Linux keeps a blocked signal even while it is
        # ignored) and stops the sweep once the handler is back and the mask lifted
        if progress:
            progress_line(f"sweep: starting {workers or os.cpu_count() or 1} local workers")
        main = threading.current_thread() is threading.main_thread()
        blocks = main and hasattr(signal, "pthread_sigmask")  # (POSIX; elsewhere a Ctrl-C in the start is lost)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if blocks else None
        held = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            with dask.config.set({"distributed.nanny.pre-spawn-environ": _worker_environ()}):
                cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.ERROR)
        finally:
            if main:
                signal.signal(signal.SIGINT, held)
            if blocks:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        client = Client(cluster, set_as_default=False)
    else:
        from distributed.comm.addressing import parse_address, parse_host_port

        try:  # a malformed address is refused before a client (and its event-loop thread) is made for it
            scheme, location = parse_address(scheduler)
            if scheme in ("tcp", "tls"):
                parse_host_port(location)
            client = _client(scheduler)
        except (OSError, ValueError, TypeError) as exc:  # (a bad address, nothing listening: TimeoutError is an OSError)
            raise SweepError(f"--scheduler {scheduler!r}: no Dask scheduler to connect to "
                             f"({' '.join(str(exc).split()) or type(exc).__name__}); expected an address such as "
                             "tcp://host:8786 of a running scheduler") from None
    bar = _Progress(spec.n_cases, kept, progress)
    interrupted = False
    try:
        futures = [client.submit(run_batch, text, str(scenario_path.parent), scenario_path.stem, spec.names,
                                 spec.metrics, a, spec.values[a:b], spec.case_time_limit, pure=False)
                   for a, b in todo]
        landed = as_completed(futures, loop=client.loop)  # (the sweep's client is not the default one)
        while not landed.is_empty():
            if stop.stopped:
                interrupted = True
                break
            if not landed.has_ready():
                time.sleep(STOP_POLL)
                bar.update(0)  # a line every LINE_EVERY seconds while a batch runs, too
                continue
            r = next(landed).result()
            with atomic_path(part / "batches" / f"batch_{r['first']:08d}.npz") as tmp:
                with tmp.open("wb") as fh:
                    np.savez(fh, first=r["first"], data=r["data"], status=r["status"],
                             messages=json.dumps(r["messages"]), columns=json.dumps(r["columns"]))
            computed += r["status"].size
            bar.update(r["status"].size)
    except KeyboardInterrupt:  # a second Ctrl-C
        interrupted = True
    finally:
        bar.close()
        with _quiet_dask():
            if cluster is not None:  # our workers too: a heartbeat in flight as the scheduler closes logs an error
                with contextlib.suppress(Exception):
                    client.run(_silence_dask_logs, on_error="ignore")
            client.close()
            if cluster is not None:
                cluster.close()
    return computed, interrupted


def _kept(part: Path, n_cases: int) -> np.ndarray:
    """Which cases the batch files in ``part`` hold."""
    done = np.zeros(n_cases, dtype=bool)
    for f in (part / "batches").glob("batch_*.npz"):
        with np.load(f, allow_pickle=False) as z:
            done[int(z["first"]) : int(z["first"]) + z["status"].size] = True
    return done


def _assemble(spec: SweepSpec, part: Path, text: str, digest: str):
    """The dataset from the batch files: parameters as coordinates (grid) or variables (sample), metrics, status."""
    import xarray as xr

    from .. import __version__

    cols = None
    data = None
    status = np.full(spec.n_cases, -1, dtype=np.int8)  # (−1: not run yet, in a partial store)
    failures: dict[str, str] = {}
    for f in sorted((part / "batches").glob("batch_*.npz")):
        with np.load(f, allow_pickle=False) as z:
            a = int(z["first"])
            c = json.loads(str(z["columns"]))
            if data is None:
                cols = c
                data = np.full((spec.n_cases, len(cols)), np.nan)
            data[a : a + z["status"].size] = z["data"]
            status[a : a + z["status"].size] = z["status"]
            failures.update(json.loads(str(z["messages"])))
    if data is None or cols is None:
        raise SweepError(f"{part}: no batch has landed yet")
    from ..schema import parameter_unit

    units = {c: (METRICS["modes"][0] if c.startswith("f_") else METRICS[c][0]) for c in cols}
    meta = {c: {"units": units[c], "long_name": (f"frequency of link {c.split('_')[1]}'s mode {c.split('_')[2]}"
                                                 if c.startswith("f_") else METRICS[c][1])} for c in cols}
    pmeta = {n: {"units": parameter_unit(n)} for n in spec.names}
    attrs = {"scenario_toml": text, "flexarm_version": __version__, "sweep_digest": digest,
             "parameters": json.dumps(list(spec.names)), "sampling": spec.sampling,
             "case_time_limit_s": "none" if spec.case_time_limit is None else float(spec.case_time_limit),
             "failures": json.dumps(failures), "metrics": json.dumps(list(spec.metrics))}
    if spec.grid is not None:
        shape = tuple(a.size for a in spec.grid)
        dims = list(spec.names)
        coords = {n: (n, a, pmeta[n]) for n, a in zip(spec.names, spec.grid)}
        variables = {c: (dims, data[:, k].reshape(shape), meta[c]) for k, c in enumerate(cols)}
        variables["status"] = (dims, status.reshape(shape), {"long_name": STATUS_TEXT})
        return xr.Dataset(variables, coords=coords, attrs=attrs)
    coords = {"case": ("case", np.arange(spec.n_cases))}
    variables = {n: ("case", spec.values[:, k], pmeta[n]) for k, n in enumerate(spec.names)}
    variables.update({c: ("case", data[:, k], meta[c]) for k, c in enumerate(cols)})
    variables["status"] = ("case", status, {"long_name": STATUS_TEXT})
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def open(path: str | Path, partial: bool = False):  # noqa: A001 - the module's reader, like xarray.open_dataset
    """The sweep's dataset from its Zarr store; with ``partial``, of a sweep that has not finished (stopped, or still
    running) from the batches in ``path.partial``: the cases not run yet have NaN metrics and ``status`` −1."""
    import xarray as xr

    if partial:
        part = _partial(Path(path))
        if not (part / "values.npz").exists():
            raise SweepError(f"{part}: no partial sweep here (or one begun before flexarm kept its cases there)")
        meta = json.loads((part / "sweep.json").read_text())
        with np.load(part / "values.npz", allow_pickle=False) as z:
            axes = tuple(z[f"axis_{k}"] for k in range(len(meta["names"]))) if "axis_0" in z.files else None
            spec = SweepSpec(names=tuple(meta["names"]), values=z["values"], metrics=tuple(meta["metrics"]), grid=axes,
                             sampling=meta["sampling"], case_time_limit=meta.get("case_time_limit"))
        ds = _assemble(spec, part, meta["scenario_toml"], meta["digest"])
    else:
        # read here, in this thread: a Dask client the caller left as the default (or a dead one) is not asked
        ds = xr.open_zarr(path, consolidated=False).load(scheduler="synchronous")
    # the metrics in the order they were asked for (a store lists its arrays by name), modes' f_<link>_<mode> by number
    asked = json.loads(ds.attrs.get("metrics", "[]"))

    def numbers(v: str) -> tuple[int, ...]:
        return tuple(int(k) for k in v.split("_")[1:])

    modes = sorted((v for v in ds.data_vars if v.startswith("f_") and v not in asked), key=numbers)
    order = [v for m in asked for v in (modes if m == "modes" else [m]) if v in ds.data_vars]
    return ds[order + [v for v in ds.data_vars if v not in order]]
