"""The order-reduction study of the AIM paper: TGM(N), TGM(k) and AIM(k of N) against a converged reference.

For each N and k < N the study simulates the scenario with the full N-mode model, the k-mode Galerkin
truncation and every AIM variant, with an explicit (RK45) and a stiff (Radau) integrator, and compares
with a reference (TGM with ``reference_modes`` modes, tight tolerance):

* tip deflection w(L) of the outer flexible link,
* root strain ε = −y_c w''(0) (y_c from the scenario's gauge at x = 0, else 1: curvature),
* the joint torque reaction carried by the beam root, EI w''(0) (N m),

as RMS and max errors relative to the reference signal's range, plus state dimension, right-hand-side
evaluations and the median wall time of up to ``repeats`` runs (fewer once a case's runs exceed
``REPEAT_BUDGET`` seconds).
"""

from __future__ import annotations

import csv
import dataclasses
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..equations.model import Model
from ..io import atomic_path
from ..reduction import AIM, TGM
from ..scenario import Scenario
from ..simulation.simulate import SCIPY_METHODS, SimulationResult, simulate

__all__ = ["StudyCase", "ReductionStudy", "reduction_study"]

VARIANTS = ("steady", "postprocessed", "euler")


class _OutOfTime(Exception):
    """A study case ran past its wall-time budget."""

#: Repeats of a case stop once its runs took this long (s): slow cases report fewer repeats.
REPEAT_BUDGET = 30.0


@dataclass
class StudyCase:
    """One reduced (or full) model integrated with one method, and its errors against the reference."""

    label: str
    kind: str
    N: int
    k: int
    method: str
    state_dim: int
    success: bool
    nfev: int
    wall: float
    tip_rms: float
    tip_max: float
    strain_rms: float
    strain_max: float
    moment_rms: float
    moment_max: float
    energy_balance: float = float("nan")
    message: str = ""
    result: SimulationResult | None = field(default=None, repr=False)

    def row(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("result")
        return d


@dataclass
class ReductionStudy:
    """Cases, the reference and the settings of a reduction study."""

    scenario: str
    link: int
    cases: list[StudyCase]
    reference: SimulationResult
    reference_label: str
    reference_wall: float
    settings: dict

    def to_markdown(self) -> str:
        """The study table (errors in % of the reference signal's range)."""
        head = ("| case | N | k | method | states | tip RMS % | tip max % | strain RMS % | strain max % | "
                "root moment RMS % | energy balance | RHS evals | wall s |")
        lines = [
            f"Scenario `{self.scenario}`, link {self.link}; reference {self.reference_label} "
            f"({self.reference_wall:.1f} s). Errors relative to the reference's range; energy balance = "
            "max|E − E0 − (W_in − W_damping)| / max|W_in| (exact for TGM, the AIM drift otherwise).",
            "",
            head,
            "|" + "---|" * (head.count("|") - 1),
        ]
        for c in self.cases:
            ok = "" if c.success else (" (stopped: " + c.message + ")" if c.message.startswith("stopped") else " (failed)")
            lines.append(
                f"| {c.label}{ok} | {c.N} | {c.k} | {c.method} | {c.state_dim} | {100 * c.tip_rms:.3g} | "
                f"{100 * c.tip_max:.3g} | {100 * c.strain_rms:.3g} | {100 * c.strain_max:.3g} | "
                f"{100 * c.moment_rms:.3g} | {c.energy_balance:.2g} | {c.nfev} | {c.wall:.3g} |"
            )
        return "\n".join(lines) + "\n"

    def write_csv(self, path: str | Path) -> Path:
        rows = [c.row() for c in self.cases]
        with atomic_path(path) as tmp:
            with open(tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
        return Path(path)

    def plot_seed_figure(self, path: str | Path) -> Path:
        """Tip deflection at x = L vs time, TGM and AIM, one panel per N (the seed's Fig. 2)."""
        from matplotlib.figure import Figure

        Ns = sorted({c.N for c in self.cases})
        fig = Figure(figsize=(10, 3.2 * len(Ns)), constrained_layout=True)
        axes = fig.subplots(len(Ns), 1, squeeze=False)[:, 0]
        ref = self.reference
        for ax, N, tag in zip(axes, Ns, "abcdefgh"):
            ax.plot(ref.t, 1e3 * ref.tip_deflection(self.link), color="k", lw=2.0, alpha=0.35,
                    label=self.reference_label)
            shown = set()
            for c in self.cases:
                if c.N != N or c.result is None or c.method != self.settings["methods"][0]:
                    continue
                if c.label in shown:
                    continue
                shown.add(c.label)
                if c.kind in ("TGM", "AIM-steady", "full"):
                    ax.plot(c.result.t, 1e3 * c.result.tip_deflection(self.link), lw=0.9,
                            ls="-" if c.kind != "TGM" else "--", label=c.label)
            ax.set_title(f"({tag}) modes are {N}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"w(L) link {self.link} (mm)")
            ax.legend(fontsize=7, ncol=3)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
        return Path(path)

    def plot_error_cost(self, path: str | Path) -> Path:
        """Root-strain and tip errors vs wall time, one point per case."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(10, 4), constrained_layout=True)
        ax1, ax2 = fig.subplots(1, 2)
        markers = {"full": "s", "TGM": "o", "AIM-steady": "^", "AIM-postprocessed": "v", "AIM-euler": "D"}
        for c in self.cases:
            if not c.success:
                continue
            m = markers.get(c.kind, "x")
            color = "C0" if c.method == "RK45" else "C3"
            for ax, err in ((ax1, c.tip_rms), (ax2, c.strain_rms)):
                ax.loglog(max(c.wall, 1e-4), max(err, 1e-12), m, color=color, ms=6, alpha=0.8)
                ax.annotate(f"{c.k}/{c.N}", (max(c.wall, 1e-4), max(err, 1e-12)), fontsize=6)
        for ax, name in ((ax1, "tip deflection"), (ax2, "root strain")):
            ax.set_xlabel("wall time (s)")
            ax.set_ylabel(f"RMS error of {name} (fraction of range)")
            ax.grid(True, which="both", alpha=0.3)
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], marker=m, ls="", color="gray", label=k) for k, m in markers.items()]
        handles += [Line2D([], [], marker="o", ls="", color=c, label=l) for c, l in (("C0", "RK45"), ("C3", "Radau"))]
        ax1.legend(handles=handles, fontsize=7)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
        return Path(path)


def _signals(res: SimulationResult, link: int, y_c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    model = res.physical
    curv = model.deflection(res.q, link, [0.0], 2)[:, 0]
    EI = model.links[link - 1].link.EI
    return res.tip_deflection(link), -y_c * curv, EI * curv


def _energy_balance(res: SimulationResult) -> float:
    """max |E − E0 − (W_in − W_damping)| / max |W_in|: zero for an exact Lagrangian model (TGM)."""
    if not res.success or res.t.size < 2 or not np.all(np.isfinite(res.work_in)):
        return float("nan")
    E = res.energy()["total"]
    scale = float(np.max(np.abs(res.work_in))) or 1.0
    return float(np.max(np.abs(E - E[0] - (res.work_in - res.dissipated))) / scale)


def _errors(sig, ref) -> tuple[float, float]:
    rng = float(np.ptp(ref)) or 1.0
    if sig.shape != ref.shape:
        return float("nan"), float("nan")
    d = sig - ref
    return float(np.sqrt(np.mean(d**2)) / rng), float(np.max(np.abs(d)) / rng)


def reduction_study(
    scenario: Scenario,
    modes: Sequence[int] = (5, 10),
    keep: Sequence[int] = (1, 2, 3),
    methods: Sequence[str] = ("RK45", "Radau"),
    variants: Sequence[str] = VARIANTS,
    reference_modes: int = 20,
    reference_method: str | None = None,
    reference_rtol: float = 1e-9,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    repeats: int = 3,
    t_end: float | None = None,
    budget: float | None = None,
    log: Callable[[str], None] | None = None,
) -> ReductionStudy:
    """Run the reduction study on ``scenario`` (forward dynamics; the outer flexible link is studied).

    The reference is TGM(``reference_modes``) at ``reference_rtol`` (atol = rtol·1e-3), integrated with
    ``reference_method`` (default "auto": the compiled Rodas4 when the damped high modes make the
    model stiff, else the compiled Dormand–Prince). ``budget`` (s) stops a case whose run takes longer; it is
    reported with the evaluations made and the time reached (the reference is never stopped).
    """
    log = log or (lambda s: None)
    sim = scenario.simulation
    t1 = sim.t_end if t_end is None else float(t_end)
    if not (np.isfinite(t1) and t1 > sim.t_start):
        raise ValueError(f"t_end = {t_end!r} is not allowed; expected a finite time > t_start = {sim.t_start}")
    if reference_modes <= max(modes):
        raise ValueError(f"reference_modes = {reference_modes!r} is not allowed; expected more than N = {max(modes)}")
    sim = dataclasses.replace(sim, t_end=t1)
    sim.check_output()
    t_eval = sim.t_eval()
    law = scenario.torque_law()
    arm = scenario.arm
    link = [i + 1 for i in arm.flexible_indices][-1]
    gauge = [g for g in scenario.gauges if g.link == link and g.x == 0.0]
    y_c = gauge[0].y_c if gauge else 1.0

    def run(model, method, r_tol, a_tol, n_rep, limit=None):
        """(result, median wall); (None, wall, evaluations, t reached) when ``limit`` seconds run out.

        scipy's methods call the torque law through a timer that stops the run at ``limit``; the
        compiled methods take the law itself (a run that exceeds ``limit`` is reported after it ends).
        """
        y0 = scenario.initial_state(model)
        walls, res = [], None
        scipy_method = method in SCIPY_METHODS
        for _ in range(max(1, n_rep)):
            start = time.perf_counter()
            count = [0, sim.t_start]

            def timed(t, theta, omega):
                count[0] += 1
                count[1] = t
                if limit is not None and time.perf_counter() - start > limit:
                    raise _OutOfTime
                return law.torque(t, theta, omega)

            try:
                res = simulate(model, (sim.t_start, t1), timed if scipy_method else law, y0=y0, method=method,
                               rtol=r_tol, atol=a_tol, t_eval=t_eval, deflection_limit=np.inf)
            except _OutOfTime:
                return None, time.perf_counter() - start, count[0], count[1]
            walls.append(time.perf_counter() - start)
            if not res.success or sum(walls) > REPEAT_BUDGET:
                break
        return res, statistics.median(walls), res.nfev, t1

    ref_model = Model(arm.with_modes(reference_modes))
    if reference_method is None:
        reference_method = "auto"  # damped high modes are overdamped and stiff: auto takes Rodas4
    log(f"reference: TGM({reference_modes}) with {reference_method}, rtol {reference_rtol:g}")
    ref, ref_wall, _, _ = run(ref_model, reference_method, reference_rtol, reference_rtol * 1e-3, 1)
    if not ref.success:
        raise RuntimeError(f"reduction study: the reference run failed: {ref.message}")
    ref_sig = _signals(ref, link, y_c)
    cases: list[StudyCase] = []
    cache: dict[tuple, StudyCase] = {}
    for N in modes:
        full = Model(arm.with_modes(N))
        models = [("full", f"TGM({N})", N, full)]
        for k in keep:
            if k >= N:
                continue
            models.append(("TGM", f"TGM({k})", k, TGM(k).reduce(full)))
            for v in variants:
                models.append((f"AIM-{v}", f"AIM-{v}({k} of {N})", k, AIM(k, variant=v).reduce(full)))
        for kind, label, k, model in models:
            for method in methods:
                key = (label, method)
                if key in cache:  # TGM(k) does not depend on N
                    cases.append(dataclasses.replace(cache[key], N=N))
                    continue
                log(f"{label} with {method}")
                res, wall, nfev, reached = run(model, method, rtol, atol, repeats, budget)
                if res is None:
                    cases.append(StudyCase(
                        label=label, kind=kind, N=N, k=k, method=method, state_dim=model.n_state, success=False,
                        nfev=nfev, wall=wall, tip_rms=np.nan, tip_max=np.nan, strain_rms=np.nan,
                        strain_max=np.nan, moment_rms=np.nan, moment_max=np.nan,
                        message=f"stopped after {budget:g} s of wall time at t = {reached:.4g} s",
                    ))
                    cache[key] = cases[-1]
                    continue
                sig = _signals(res, link, y_c) if res.t.size == t_eval.size else None
                errs = [_errors(s, r) for s, r in zip(sig, ref_sig)] if sig else [(np.nan, np.nan)] * 3
                case = StudyCase(
                    label=label, kind=kind, N=N, k=k, method=method, state_dim=model.n_state,
                    success=res.success, nfev=res.nfev, wall=wall,
                    tip_rms=errs[0][0], tip_max=errs[0][1], strain_rms=errs[1][0], strain_max=errs[1][1],
                    moment_rms=errs[2][0], moment_max=errs[2][1], energy_balance=_energy_balance(res),
                    message=res.message, result=res,
                )
                cache[key] = case
                cases.append(case)
    settings = dict(modes=list(modes), keep=list(keep), methods=list(methods), variants=list(variants),
                    reference_modes=reference_modes, rtol=rtol, atol=atol, repeats=repeats, t_end=t1, y_c=y_c)
    return ReductionStudy(scenario=scenario.name, link=link, cases=cases, reference=ref,
                          reference_label=f"TGM({reference_modes}) {reference_method} rtol {reference_rtol:g}",
                          reference_wall=ref_wall, settings=settings)
