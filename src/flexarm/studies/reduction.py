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
import math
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
            f"Scenario `{self.scenario}`, link {self.link}; cases at rtol {self.settings.get('rtol', float('nan')):g}, "
            f"atol {self.settings.get('atol', float('nan')):g}; reference {self.reference_label} "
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

    #: the CSV's error columns, as fractions of the reference signal's range (the Markdown table gives them in %)
    FRACTIONS = ("tip_rms", "tip_max", "strain_rms", "strain_max", "moment_rms", "moment_max")

    def write_csv(self, path: str | Path) -> Path:
        """The cases, one row each; the error columns are named ``…_fraction`` (of the reference's range)."""
        rows = [{(f"{k}_fraction" if k in self.FRACTIONS else k): v for k, v in c.row().items()} for c in self.cases]
        with atomic_path(path) as tmp:
            with open(tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
        return Path(path)

    def plot_seed_figure(self, path: str | Path) -> Path:
        """Tip deflection at x = L vs time (the seed's Fig. 2), and below it the error of every model.

        Per N, panels sharing the time axis:

        * the overlay: w(L) (mm) of the reference (thick grey) and of every model of N integrated with
          the first method;
        * one error panel per method: |w(L) − w_ref(L)| (mm, log scale) of every successful case of
          that N and method whose output times equal the reference's, one line per case. Colour =
          retained modes k (black: the full TGM(N)), line style and marker = kind of model, the same
          in the overlay and in :meth:`plot_error_cost`. Exact zeros (e.g. at t = 0) and values below
          1e-16 × the reference's range are masked: the log axis shows only resolved differences.
        """
        from .. import plots

        ref = self.reference
        w_ref = 1e3 * ref.tip_deflection(self.link)
        floor = 1e-16 * (float(np.ptp(w_ref)) or float(np.max(np.abs(w_ref))) or 1.0)
        Ns = sorted({c.N for c in self.cases})
        methods = self._methods()
        colors = _k_colors(self.cases)
        every = max(1, ref.t.size // 25)
        per_N = 1 + len(methods)
        most = max((len({c.label for c in self.cases if c.N == N}) for N in Ns), default=0)
        fig = plots.new_figure(11.0 if most <= 9 else 13.5, (2.6 + 3.0 * len(methods)) * len(Ns) + 0.4)
        axes = fig.subplots(per_N * len(Ns), 1, sharex=True, squeeze=False,
                            gridspec_kw={"height_ratios": ([1.0] + [1.2] * len(methods)) * len(Ns)})[:, 0]
        tags = iter("abcdefghijklmnopqrstuvwxyz" * 4)
        for n_i, N in enumerate(Ns):
            ax = axes[per_N * n_i]
            ax.plot(ref.t, w_ref, color="0.6", lw=4.0, alpha=0.6, zorder=1, label=f"reference {self.reference_label}")
            err_axes = dict(zip(methods, axes[per_N * n_i + 1:per_N * (n_i + 1)]))
            shown: set[tuple[str, str]] = set()
            for c in self.cases:
                key = (c.label, c.method)
                if c.N != N or c.result is None or key in shown or c.method not in err_axes:
                    continue
                shown.add(key)
                style = _line_style(c, colors, every)
                w = 1e3 * c.result.tip_deflection(self.link)
                if c.method == methods[0]:
                    ax.plot(c.result.t, w, lw=0.9, zorder=2, **{**style, "ms": 3})
                if c.success and _same_times(c.result.t, ref.t):
                    err = np.abs(w - w_ref)
                    err_axes[c.method].plot(c.result.t, np.where(err > floor, err, np.nan), lw=1.1, label=c.label,
                                            **style)
            ax.set_title(f"({next(tags)}) tip deflection: reference and the models of N = {N} ({methods[0]}); "
                         "their differences below", fontsize=10)
            ax.set_ylabel(f"w(L), link {self.link} (mm)")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="best")
            for method, ax_err in err_axes.items():
                ax_err.set_yscale("log")
                ax_err.set_title(f"({next(tags)}) error against the reference: models of N = {N}, {method}",
                                 fontsize=10)
                ax_err.set_ylabel("|w(L) − w_ref(L)| (mm)")
                ax_err.grid(True, which="major", alpha=0.35)
                ax_err.grid(True, which="minor", alpha=0.1)
                if ax_err.get_lines():
                    n_lines = len(ax_err.get_lines())
                    ax_err.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                                  ncol=1 if n_lines <= 9 else 2)
                else:
                    ax_err.text(0.5, 0.5, "no successful case shares the reference's output times",
                                transform=ax_err.transAxes, ha="center", va="center", fontsize=9)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"{self.scenario}: tip deflection of link {self.link}; colour = retained modes k, "
                     "line style = model", fontsize=11)
        return plots.save_figure(fig, path)

    def plot_error_cost(self, path: str | Path) -> Path:
        """RMS tip-deflection and root-strain errors vs wall time (log–log), one point per case.

        One row of panels per N (the models of that N: the full TGM(N), TGM(k) and the AIM(k of N)
        variants), shared axes. Marker = kind of model, colour = retained modes k (black: the full
        model), as in :meth:`plot_seed_figure`; filled for the first method, hollow for the others.
        Each row has a legend with one entry per case label (and one per method when there are
        several). Cases without an error (failed, stopped, or sampled at other times than the
        reference) are listed in the title.
        """
        from matplotlib.lines import Line2D

        from .. import plots

        methods = self._methods()
        colors = _k_colors(self.cases)
        Ns = sorted({c.N for c in self.cases})
        rows = []
        for N in Ns:
            labels = list(dict.fromkeys(c.label for c in self.cases if c.N == N))
            rows.append((N, labels))
        n_entries = max(len(lb) for _, lb in rows) + (len(methods) if len(methods) > 1 else 0)
        ncol = 1 if n_entries <= 12 else 2
        row_h = max(3.6, 0.25 * math.ceil(n_entries / ncol) + 1.2)
        fig = plots.new_figure(12.5 if ncol == 1 else 14.5, row_h * len(Ns) + 0.5)
        axes = fig.subplots(len(Ns), 2, sharex=True, sharey="col", squeeze=False)
        missing: list[str] = []
        tags = iter("abcdefghijklmnopqrstuvwxyz" * 4)
        for (ax1, ax2), (N, labels) in zip(axes, rows):
            handles: dict[str, Line2D] = {}
            seen: set[tuple[str, str]] = set()
            for c in self.cases:
                key = (c.label, c.method)
                if c.N != N or key in seen:
                    continue
                seen.add(key)
                if not (c.success and np.isfinite(c.tip_rms) and np.isfinite(c.strain_rms)):
                    missing.append(c.label if len(methods) == 1 else f"{c.label} {c.method}")
                    continue
                hollow = c.method != methods[0]
                col = colors[c.k if c.kind != "full" else None]
                style = dict(marker=_MARKERS.get(c.kind, "X"), ls="", ms=8, color=col, mew=1.5, alpha=0.85)
                for ax, err in ((ax1, c.tip_rms), (ax2, c.strain_rms)):
                    ax.plot([max(c.wall, 1e-5)], [max(err, 1e-14)], mfc="none" if hollow else col, **style)
                handles.setdefault(c.label, Line2D([], [], label=c.label, mfc=col, **style))
            entries = [handles[lb] for lb in labels if lb in handles]
            if len(methods) > 1:
                entries += [Line2D([], [], marker="o", ls="", ms=8, color="0.3", mew=1.5,
                                   mfc="0.3" if i == 0 else "none", label=m) for i, m in enumerate(methods)]
            for ax, name in ((ax1, "tip deflection w(L)"), (ax2, "root strain")):
                ax.set_xscale("log")
                ax.set_yscale("log")
                ax.set_ylabel(f"RMS error of {name}\n(fraction of the reference's range)")
                ax.set_title(f"({next(tags)}) {name}, models of N = {N}", fontsize=10)
                ax.grid(True, which="major", alpha=0.35)
                ax.grid(True, which="minor", alpha=0.1)
            if entries:
                ax2.legend(handles=entries, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                           borderaxespad=0.0, ncol=ncol)
        for ax in axes[-1]:
            ax.set_xlabel("wall time per run (s)")
        note = (f"{self.scenario}, link {self.link}: error vs cost; reference {self.reference_label} "
                f"({self.reference_wall:.3g} s). Colour = retained modes k (black: full TGM(N)), marker = model")
        if missing:
            note += "\nnot shown (failed, stopped or no error): " + ", ".join(dict.fromkeys(missing))
        fig.suptitle(note, fontsize=9)
        return plots.save_figure(fig, path)

    def _methods(self) -> list[str]:
        """The integration methods of the study, in the order given (the first is the main one)."""
        given = list(self.settings.get("methods") or [])
        return given + sorted({c.method for c in self.cases} - set(given))


#: Line style and marker of each kind of model, in the time plots and the error-cost plot.
_LINESTYLES = {"full": "-", "TGM": "--", "AIM-steady": "-", "AIM-postprocessed": "-.", "AIM-euler": ":"}
_MARKERS = {"full": "s", "TGM": "o", "AIM-steady": "^", "AIM-postprocessed": "v", "AIM-euler": "D"}


def _k_colors(cases: Sequence[StudyCase]) -> dict[int | None, str]:
    """Colour per retained-mode count k of the reduced models (tab10 in increasing k); None: the full model."""
    ks = sorted({c.k for c in cases if c.kind != "full"})
    palette = [f"C{i}" for i in range(10)]
    out: dict[int | None, str] = {k: palette[i % len(palette)] for i, k in enumerate(ks)}
    out[None] = "k"
    return out


def _line_style(case: StudyCase, colors: dict[int | None, str], every: int) -> dict:
    col = colors[case.k if case.kind != "full" else None]
    return dict(color=col, ls=_LINESTYLES.get(case.kind, "-"), marker=_MARKERS.get(case.kind, "X"), ms=4,
                markevery=every)


def _same_times(t: np.ndarray, t_ref: np.ndarray) -> bool:
    """True when ``t`` are the reference's output times (the pointwise error is defined)."""
    return t.shape == t_ref.shape and bool(np.array_equal(t, t_ref))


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
    gauge = [g for g in scenario.sensors if g.type == "strain" and g.link == link and g.x == 0.0]
    y_c = gauge[0].y if gauge else 1.0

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
