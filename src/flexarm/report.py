"""Tables and texts of flexarm's results, for the terminal (rich tables) and Markdown: the beam modes, a run's
summary, a linear model's modes, a controller's design and metrics, the reduction study's files.

The command line and the main job print and write these; they hold no physics (every number is read from a
result, a model or a study).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rich.table import Table
from rich.text import Text

from .io import atomic_path

if TYPE_CHECKING:
    from .description import Arm
    from .modes.beam import BeamModes

__all__ = [
    "modes_json", "mode_plot_title", "modes_tables", "modes_markdown", "payload_table", "link_statistics",
    "simulation_tables", "write_study", "linear_table", "control_tables",
]


def modes_json(modes: dict[int, BeamModes]) -> dict:
    """``{"links": [{"index", "lambda", "omega", "frequency_hz"}, ...]}`` with 1-based link indices."""
    return {
        "links": [
            {
                "index": i + 1,
                "lambda": bm.lam.tolist(),
                "omega": bm.omega.tolist(),
                "frequency_hz": bm.frequency_hz.tolist(),
            }
            for i, bm in sorted(modes.items())
        ]
    }


def _link_params(arm: Arm, i: int) -> str:
    link = arm.links[i]
    return f"L = {link.length:g} m, ρ = {link.mass_per_length:g} kg/m, EI = {link.EI:g} N m²"


def _link_title(arm: Arm, i: int) -> str:
    return f"link {i + 1} ({arm.links[i].mode_shapes}): {_link_params(arm, i)}"


def mode_plot_title(arm: Arm, i: int, bm: BeamModes, name: str = "") -> str:
    """Three-line title of a mode-shape plot: arm and link, beam data, tip load."""
    head = f"{name}: " if name else ""
    return f"{head}link {i + 1} ({arm.links[i].mode_shapes})\n{_link_params(arm, i)}\n{_tip_text(bm)}"


def _tip_text(bm: BeamModes) -> str:
    tip = bm.tip
    return f"tip load: M = {tip.mass:.6g} kg, S = {tip.first_moment:.6g} kg m, J = {tip.inertia:.6g} kg m²"


def modes_tables(arm: Arm, modes: dict[int, BeamModes]) -> list[Table]:
    """One rich table per flexible link: n, λn, ωn (rad/s), fn (Hz), with the tip load in the caption."""
    tables = []
    for i, bm in sorted(modes.items()):
        t = Table(title=_link_title(arm, i), caption=_tip_text(bm), title_justify="left", caption_justify="left",
                  min_width=72)
        t.add_column("mode n", justify="right")
        t.add_column("λn = βn L", justify="right")
        t.add_column("ωn (rad/s)", justify="right")
        t.add_column("fn (Hz)", justify="right")
        for k in range(bm.n):
            t.add_row(str(k + 1), f"{bm.lam[k]:.6f}", f"{bm.omega[k]:.6g}", f"{bm.frequency_hz[k]:.6g}")
        tables.append(t)
    return tables


def modes_markdown(arm: Arm, modes: dict[int, BeamModes], title: str | None = None) -> str:
    """The modal tables as Markdown (one table per flexible link)."""
    out = [f"## {title}\n"] if title else []
    for i, bm in sorted(modes.items()):
        out.append(f"### {_link_title(arm, i)}\n")
        out.append(_tip_text(bm) + "\n")
        out.append("| mode n | λn = βn L | ωn (rad/s) | fn (Hz) |")
        out.append("|---:|---:|---:|---:|")
        for k in range(bm.n):
            out.append(f"| {k + 1} | {bm.lam[k]:.6f} | {bm.omega[k]:.6g} | {bm.frequency_hz[k]:.6g} |")
        out.append("")
    return "\n".join(out) + "\n"


def payload_table(study) -> Table:
    t = Table(title="natural frequencies (Hz) vs payload (tip mass of the last link)", title_justify="left")
    for h in study.headers():
        t.add_column(h, justify="right")
    for p, m in enumerate(study.payloads):
        cells = [f"{m:g}"]
        for j in study.links:
            cells += [study.cell(j, p, k) for k in range(study.n_modes(j))]
        t.add_row(*cells)
    dep = [f"link {j}" for j in study.links if study.dependent[j]]
    if dep:
        t.caption = (
            f"{', '.join(dep)}: min – max over the outer joint angles (all set to the same θ, "
            f"{study.n_angles} samples of [0, 2π])"
        )
        t.caption_justify = "left"
    return t


def link_statistics(result) -> dict[int, dict[str, float]]:
    """Per flexible link (1-based): peak |w_tip| (m), final w_tip (m), max |w(x)|/L over the run."""
    model = result.physical
    out: dict[int, dict[str, float]] = {}
    for j in result.flexible_links:
        w = result.tip_deflection(j)
        L = model.links[j - 1].link.length
        if w.size:
            out[j] = {"peak": float(np.nanmax(np.abs(w))), "final": float(w[-1]),
                      "ratio": result.peak_deflection[j] / L}
        else:
            out[j] = {"peak": float("nan"), "final": float("nan"), "ratio": float("nan")}
    return out


def simulation_tables(result) -> list[Table]:
    """Rich tables summarizing a run: solver outcome, flexible links, joints, sensors (gauges included)."""
    run = Table(title=f"simulation: {result.attrs.get('scenario', '')}", title_justify="left", show_header=False)
    run.add_column("", style="bold")
    run.add_column("")
    run.add_row("success", "yes" if result.success else Text("no", style="red"))
    run.add_row("message", str(result.message))
    run.add_row("method", str(result.method))
    run.add_row("model", result.model.describe())
    run.add_row("output times", f"{result.t.size} ({result.t[0]:g} … {result.t[-1]:g} s)" if result.t.size else "0")
    run.add_row("nfev", str(result.nfev))
    run.add_row("wall time", f"{result.wall_time:.3g} s")
    if result.flexible_links:  # (the run record's max_deflection_ratio: the tips at every step count too)
        run.add_row("max |w|/L", f"{result.max_deflection_ratio:.4g} (output rows and integration steps)")
    tables = [run]
    stats = link_statistics(result)
    if stats:
        links = Table(title="flexible links", title_justify="left")
        for h in ("link", "peak |w_tip| (mm)", "final w_tip (mm)", "max |w|/L at the rows"):
            links.add_column(h, justify="right")
        for j, s in stats.items():
            links.add_row(str(j), f"{1e3 * s['peak']:.5g}", f"{1e3 * s['final']:.5g}", f"{s['ratio']:.4g}")
        tables.append(links)
    joints = Table(title="joints", title_justify="left")
    for h in ("joint", "final θ (rad)", "peak |τ| (N m)"):
        joints.add_column(h, justify="right")
    for i in range(result.tau.shape[0]):
        th = result.theta[i]
        tau = result.tau[i]
        joints.add_row(
            str(i + 1),
            f"{th[-1]:.6g}" if th.size else "-",
            f"{np.nanmax(np.abs(tau)):.5g}" if tau.size else "-",
        )
    tables.append(joints)
    if result.sensor_labels and result.t.size:
        st = Table(title="sensors", title_justify="left")
        for h in ("sensor", "unit", "peak |value|", "final value"):
            st.add_column(h, justify="right")
        units = result.units
        for name in result.sensor_labels:
            v = result.outputs[name]
            st.add_row(name, units[name], f"{np.nanmax(np.abs(v)):.5g}", f"{v[-1]:.5g}")
        tables.append(st)
    return tables


def write_study(study, out: Path) -> list[Path]:
    """Write the study table (Markdown), CSV and the two figures under ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"reduction_{study.scenario}"
    md = Path(f"{stem}.md")
    with atomic_path(md) as tmp:
        tmp.write_text(study.to_markdown())
    return [md, study.write_csv(f"{stem}.csv"), study.plot_seed_figure(f"{stem}_tip.png"),
            study.plot_error_cost(f"{stem}_error_cost.png")]


def linear_table(lm) -> Table:
    """The modes of a linear model: frequency (Hz), damping ratio, rigid-body and divergent modes marked."""
    t = Table(title=f"modes of {lm.model}, joints {lm.joints}, θ = {', '.join(f'{v:g}' for v in lm.theta)} rad"
              + (f", ω = {', '.join(f'{v:g}' for v in lm.omega)} rad/s" if np.any(lm.omega) else ""),
              title_justify="left")
    for h in ("mode", "f (Hz)", "ζ", ""):
        t.add_column(h, justify="right")
    for k, m in enumerate(lm.modes()):
        if m.divergent:  # a statically unstable pair ±σ: no frequency
            t.add_row(str(k + 1), "-", "-", f"divergent, σ = {m.growth_rate:.4g} 1/s")
            continue
        t.add_row(str(k + 1), "0" if m.rigid else f"{m.frequency_hz:.6g}", "-" if m.rigid else f"{m.damping_ratio:.4g}",
                  "rigid-body" if m.rigid else "")
    return t


def plan_table(report) -> Table:
    """A plan's figures (``flexarm plan``): its move, its check on the plant, the bounds it is compared with."""
    info = report.info
    t = Table(title=f"{info['objective']}-optimal plan", title_justify="left", show_header=False)
    t.add_column("", style="bold")
    t.add_column("")
    pd = info.get("zvd_pd") or {}

    def s(v, fmt="{:.4g}"):
        return "-" if v is None else fmt.format(v)

    rows = [
        ("planning model", info["planning_model"]), ("plant", info["plant"]),
        ("target (rad)", ", ".join(f"{v:g}" for v in info["target"])),
        ("move time (s)", s(info["move_time_s"])),
        ("rigid arm's minimum time (s)", s(info["rigid_min_time_s"])),
        ("move time / rigid minimum", s(info["time_over_rigid"], "{:.3f}")),
        ("peak torque (N m)", ", ".join(f"{v:.3g}" for v in info["peak_tau"])
         + f"  (limits {', '.join(f'{v:g}' for v in info['torque_limit'])})"),
        ("peak tip deflection (m)", s(info["peak_tip_m"], "{:.3g}")),
        ("residual vibration on the plant (m)", f"{info['residual_vibration_m']:.3g}  (limit "
                                                f"{info['residual_limit_m']:g})"),
        ("final angle error (rad)", s(info["final_angle_error_rad"], "{:.3g}")),
        ("settled within the residual (s)", s(info["settled_s"])),
    ]
    if pd:
        rows.append(("ZVD-shaped PD settled (s)", s(pd.get("settled_s")) + (f"  ({pd['reason']})" if "reason" in pd else
                     f"  (a {pd['reference_move_time_s']:.3g} s move, the shortest within the limits)")))
    rows += [("solve time (s)", f"{info['solve_time_s']:.3g}  (ipopt {info['ipopt']['iterations']} iterations, "
                                f"{info['ipopt']['status']})")]
    for k, v in rows:
        t.add_row(k, v)
    t.add_row("success", "yes" if report.success else Text(f"no: {report.message}", style="red"))
    return t


def control_tables(report) -> list[Table]:
    """The design and the closed-loop metrics (and the PD baseline's) as tables."""
    info = report.info
    head = Table(title=f"{report.settings.type} controller", title_justify="left", show_header=False)
    head.add_column("", style="bold")
    head.add_column("")
    head.add_row("design model", info["design_model"])
    head.add_row("plant", info["plant"])
    head.add_row("target (rad)", ", ".join(f"{v:g}" for v in info["target"]))
    if "joint_bandwidth_hz" in info:
        head.add_row("joint bandwidth (Hz)", ", ".join(f"{v:.3g}" for v in info["joint_bandwidth_hz"]))
    if "shaper" in info:
        sh = info["shaper"]
        head.add_row("shaper", f"{sh['kind']} at {sh['frequency_hz']:.4g} Hz, ζ = {sh['damping_ratio']:.3g}, "
                     f"{len(sh['times'])} impulses over {sh['times'][-1]:.3g} s")
    if "mpc" in info:
        mp = info["mpc"]
        sm = mp["solve_ms"]
        head.add_row("MPC", f"{mp['horizon']} intervals of {mp['dt_s']:g} s on {mp['prediction_model']}")
        head.add_row("MPC solve (ms)", f"median {sm['median']:.3g}, p95 {sm['p95']:.3g}, max {sm['max']:.3g}; "
                     f"{mp['failures']} failed, {mp['over_period']} over the period, of {mp['iterations']}")
        head.add_row("peak torque (N m)", ", ".join(f"{v:.3g}" for v in report.metrics.get("peak_tau") or []))
    if "design_file" in info:  # a saved design run on this scenario's arm
        df = info["design_file"]
        differs = df.get("arm_differs") or []
        head.add_row("design file", f"made on {df.get('scenario')!s}; "
                     + ("the same arm" if not differs else "this arm differs in " + ", ".join(differs)))
    final = [v for k, v in report.metrics.items() if k.startswith("final_theta_")]  # (in joint order)
    if final:
        head.add_row("final θ (rad)", ", ".join(f"{v:.6g}" for v in final))
    head.add_row("success", "yes" if report.result.success else Text(f"no: {report.result.message}", style="red"))
    rows = Table(title="closed loop on the plant", title_justify="left")
    cols = [("", report.metrics)] + ([("PD, equal bandwidth", report.baseline_metrics)] if report.baseline_metrics else [])
    rows.add_column("quantity")
    for name, _ in cols:
        rows.add_column(name or report.settings.type, justify="right")
    keys: list[tuple[str, str, str]] = []
    for k, v in report.metrics.items():
        if isinstance(v, dict):
            for kk in v:
                if kk != "reason":
                    keys.append((k, kk, f"{k} {kk}"))
            if "reason" in v:
                head.add_row(f"{k}", f"not measured: {v['reason']}")

    def cell(value) -> str:
        return "n/a" if value is None else f"{value:.4g}"

    for k, kk, label in keys:
        rows.add_row(label, *[cell(m.get(k, {}).get(kk, float("nan"))) for _, m in cols])
    return [head, rows]

