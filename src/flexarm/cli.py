"""Command line interface: ``flexarm modes``, ``simulate``, ``reduce`` and ``validate``.

Errors in the user's input (arm or scenario files, options) are reported as ONE line
``error: <message>`` on stderr with exit status 2, never a traceback. A simulation that fails
(diverges, the integrator gives up) still writes what it computed and exits with status 1.
"""

from __future__ import annotations

import json
import logging
import signal
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Iterator, NoReturn

import numpy as np
import typer
from numpy.typing import NDArray
from rich.console import Console
from rich.text import Text
from rich.table import Table

from .description import Arm, DescriptionError
from .modes.beam import BeamModes
from .modes.loads import link_modes
from .io import atomic_path
from .scenario import Scenario, ScenarioError
from .inputs.expr import ExpressionError, parse
from .inputs.torques import InputError

__all__ = [
    "app",
    "main",
    "parse_theta",
    "modes_json",
    "modes_tables",
    "modes_markdown",
    "mode_plot_title",
    "simulation_tables",
    "link_statistics",
]

app = typer.Typer(
    name="flexarm",
    help="Dynamics of planar flexible-link robot arms: natural frequencies and simulations.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,  # help texts are plain: "[arm]" is a TOML table, not markup
)

#: Exceptions that are the user's to fix: reported as one line, exit status 2.
USER_ERRORS: tuple[type[BaseException], ...] = (
    DescriptionError,
    ScenarioError,
    InputError,
    ExpressionError,
    ValueError,
    OSError,
)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None:
        text = f"{exc.filename}: {exc.strerror or exc}"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def _fail(message: str, code: int = 2) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


@contextmanager
def _user_errors() -> Iterator[None]:
    """Turn :data:`USER_ERRORS` into ``error: <message>`` on stderr and exit status 2; a run stopped by Ctrl-C or
    SIGTERM into a line saying where, and exit status 130 or 143."""
    from .simulation.monitor import Interrupted, Terminated

    try:
        yield
    except typer.Exit:
        raise
    except (Interrupted, Terminated) as exc:
        typer.echo(f"stopped: {exc.result.message}; nothing more was computed", err=True)
        raise typer.Exit(143 if isinstance(exc, Terminated) else 130) from None
    except USER_ERRORS as exc:
        _fail(_one_line(exc))


def _console() -> Console:
    """A console that prints text as it is: no markup, so "[inf]" or "[arm]" in a message survive."""
    return Console(highlight=False, markup=False)


def _version(value: bool) -> None:
    if value:
        from . import __version__

        typer.echo(f"flexarm {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """Dynamics of planar flexible-link robot arms (natural frequencies, simulations)."""


# =========================================================================== modes


def parse_theta(text: str, n: int) -> NDArray[np.float64]:
    """Joint angles from ``"θ1,θ2,..."``: ``n`` numbers or constant expressions (``pi/2``), in rad."""
    expected = f"expected {n} comma-separated joint angles (rad), e.g. {','.join(['0'] * n)}"
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != n or any(not p for p in parts):
        raise ValueError(f"--theta {text!r} is not allowed; {expected}")
    out = []
    for p in parts:
        try:
            expr = parse(p)
        except ExpressionError as exc:
            raise ValueError(f"--theta {text!r} is not allowed: {exc}; {expected}") from None
        value = expr(0.0) if expr.is_constant() else float("nan")
        if not np.isfinite(value):
            raise ValueError(f"--theta {text!r} is not allowed; {expected}")
        out.append(float(value))
    return np.asarray(out)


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


def _payload_table(study) -> Table:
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


@app.command()
def modes(
    arm_file: Annotated[Path, typer.Argument(metavar="ARM.toml", help="TOML file with an [arm] table.")],
    n_modes: Annotated[int | None, typer.Option("--modes", help="Number of modes of every flexible link.")] = None,
    theta: Annotated[
        str | None,
        typer.Option("--theta", help="Joint angles θ1,θ2,... (rad) for configuration-dependent tip loads; default 0."),
    ] = None,
    payload: Annotated[
        str | None,
        typer.Option(
            "--payload",
            help="Payload study start:stop:count (kg, linspace): tip mass of the last link; "
            "min/max over the outer joint angles for configuration-dependent links.",
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Directory for modes_link{j}.png (or payload.png with --payload)."),
    ] = None,
    json_output: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
) -> None:
    """Natural frequencies and mode shapes of the flexible links of an arm."""
    with _user_errors():
        arm = Arm.from_toml(arm_file)
        if n_modes is not None:
            arm = arm.with_modes(n_modes)
        if not arm.flexible_indices:
            raise ValueError(f"{arm_file}: the arm has no flexible link")
        if payload is not None:
            if theta is not None:
                raise ValueError("--theta cannot be combined with --payload (the study sweeps the outer joint angles)")
            _payload_command(arm, arm_file, payload, plot, json_output)
            return
        th = parse_theta(theta, arm.n_links) if theta is not None else None
        found = link_modes(arm, th)
        if plot is not None:
            from .plots import plot_mode_shapes

            for i, bm in found.items():
                plot_mode_shapes(bm, Path(plot) / f"modes_link{i + 1}.png",
                                 title=mode_plot_title(arm, i, bm, Path(arm_file).stem))
        if json_output:
            typer.echo(json.dumps(modes_json(found)))
            return
        console = _console()
        if th is not None:
            console.print(f"joint angles θ = {', '.join(f'{v:g}' for v in th)} rad")
        for table in modes_tables(arm, found):
            console.print(table)
        if plot is not None:
            console.print(f"mode-shape plots written to {plot}/")


def _payload_command(arm: Arm, arm_file: Path, spec: str, plot: Path | None, json_output: bool) -> None:
    from .studies.payload import parse_payloads, payload_study

    payloads = parse_payloads(spec)
    study = payload_study(arm, payloads, name=Path(arm_file).stem)
    if plot is not None:
        from .plots import plot_payload_study

        plot_payload_study(study, Path(plot) / "payload.png")
    if json_output:
        typer.echo(json.dumps(study.to_dict()))
        return
    console = _console()
    console.print(_payload_table(study))
    if plot is not None:
        console.print(f"payload plot written to {Path(plot) / 'payload.png'}")


# =========================================================================== simulate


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
    tables = [run]
    stats = link_statistics(result)
    if stats:
        links = Table(title="flexible links", title_justify="left")
        for h in ("link", "peak |w_tip| (mm)", "final w_tip (mm)", "max |w|/L"):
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


def _animation_writer(path: Path) -> None:
    """Refuse an --animate path whose format cannot be written here, before the run."""
    if path.suffix.lower() == ".mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise ValueError(f"--animate {str(path)!r}: writing MP4 needs ffmpeg, which is not installed; "
                             "use a .gif path")


def _progress_logging(quiet: bool) -> None:
    """Progress lines (when stderr is not a terminal) go to stderr through the ``flexarm`` logger."""
    logger = logging.getLogger("flexarm")
    if quiet or any(getattr(h, "_flexarm_cli", False) for h in logger.handlers):
        return
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s flexarm: %(message)s", "%H:%M:%S"))
    handler._flexarm_cli = True  # type: ignore[attr-defined]
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)


#: exit status of a run stopped by a signal: 128 + the signal number (130 for Ctrl-C, 143 for SIGTERM).
STOP_EXIT = {"SIGINT": 128 + signal.SIGINT, "SIGTERM": 128 + signal.SIGTERM}


@app.command()
def simulate(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    out: Annotated[Path | None, typer.Option("--out", help="Write the results to NetCDF (e.g. results.nc).")] = None,
    csv: Annotated[
        Path | None,
        typer.Option("--csv", help="Write the results to CSV (e.g. results.csv; the run record beside it in "
                     "results.csv.json)."),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Directory for joints.png, tip_deflection.png, torques.png, snapshots.png."),
    ] = None,
    animate: Annotated[
        Path | None, typer.Option("--animate", help="Write an animation of the moving arm (.gif; .mp4 with ffmpeg).")
    ] = None,
    frames: Annotated[int, typer.Option("--frames", help="Frames of the --animate animation (1..100).")] = 100,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")] = False,
    progress: Annotated[
        bool, typer.Option("--progress", help="Progress as a line every few seconds on stderr, even in a terminal.")
    ] = False,
) -> None:
    """Simulate a scenario (forward or inverse dynamics) and summarize the run.

    Ctrl-C or SIGTERM stops the run cleanly: what was computed is written, marked interrupted, and the
    exit status is 130 (143 for SIGTERM). A failed run writes what it computed and exits with 1.
    """
    from .io import check_output_directory, check_output_path, write_csv, write_netcdf
    from .scenario import Scenario

    console = _console()
    with _user_errors():
        if not 1 <= frames <= 100:
            raise ValueError(f"--frames {frames} is not allowed; expected an integer from 1 to 100")
        if quiet and progress:
            raise ValueError("--quiet and --progress cannot be combined")
        for path, kind, option in ((out, "netcdf", "--out"), (csv, "csv", "--csv"), (animate, "animation", "--animate")):
            if path is not None:
                check_output_path(path, kind, option)
        if animate is not None:
            _animation_writer(animate)
        if plot is not None:
            check_output_directory(plot, "--plot")
        sc = Scenario.from_toml(scenario_file)
        _progress_logging(quiet)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = sc.run(progress=False if quiet else ("lines" if progress else True), on_signal="return")
        written: list[Path] = []
        nothing = result.t.size <= 1 and not result.success
        if nothing and (out or csv or plot or animate):
            console.print(f"nothing written: the run computed nothing past t = {sc.simulation.t_start:g} s",
                          style="yellow")
        else:
            if out is not None:
                written.append(write_netcdf(result, out, scenario=sc.name, source=str(scenario_file),
                                            scenario_toml=Path(scenario_file).read_text()))
            if csv is not None:
                written += [write_csv(result, csv, scenario=sc.name, source=str(scenario_file))]
                from .io import sidecar_path

                written.append(sidecar_path(csv))
            if result.t.size >= 2:
                if plot is not None:
                    from .plots import plot_simulation

                    written += plot_simulation(result, plot)
                if animate is not None:
                    from .animate import animate_result

                    written.append(animate_result(result, animate, max_frames=frames))
            elif plot is not None or animate is not None:
                console.print("fewer than 2 output times: no plots or animation", style="yellow")
    for table in simulation_tables(result):
        console.print(table)
    notes = list(result.warnings)
    notes += [str(w.message) for w in caught if str(w.message) not in notes]
    for note in notes:
        console.print(Text("warning: ", style="yellow") + Text(note))
    for path in written:
        console.print(f"wrote {path}")
    if result.interrupted:
        where = f"; results up to t = {result.t[-1]:.6g} s written to {', '.join(map(str, written))}" if written else ""
        typer.echo(f"simulation {result.message}{where}", err=True)
        raise typer.Exit(STOP_EXIT.get(result.attrs.get("stop_signal"), 130))
    if not result.success:
        typer.echo(f"simulation failed: {' '.join(str(result.message).split())}", err=True)
        raise typer.Exit(1)


# =========================================================================== reduce


def _int_list(text: str, name: str) -> list[int]:
    try:
        vals = [int(p) for p in str(text).split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated integers 1..40") from None
    if not vals or any(not 1 <= v <= 40 for v in vals):
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated integers 1..40")
    return vals


def write_study(study, out: Path) -> list[Path]:
    """Write the study table (Markdown), CSV and the two figures under ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"reduction_{study.scenario}"
    md = Path(f"{stem}.md")
    with atomic_path(md) as tmp:
        tmp.write_text(study.to_markdown())
    return [md, study.write_csv(f"{stem}.csv"), study.plot_seed_figure(f"{stem}_tip.png"),
            study.plot_error_cost(f"{stem}_error_cost.png")]


@app.command()
def reduce(
    scenario: Path = typer.Argument(..., help="Scenario TOML file (forward dynamics)."),
    modes: str = typer.Option("5,10", "--modes", help="Full model sizes N, comma-separated."),
    keep: str = typer.Option("1,2,3", "--keep", help="Kept modes k (< N), comma-separated."),
    methods: str = typer.Option("auto", "--methods", help="Integrators, comma-separated (auto, RK45-compiled, Radau, ...)."),
    t_end: float | None = typer.Option(None, "--t-end", help="Shorten the scenario's time span (s)."),
    reference_modes: int = typer.Option(20, "--reference-modes", help="Modes of the converged reference."),
    reference_rtol: float = typer.Option(1e-9, "--reference-rtol", help="Tolerance of the reference."),
    reference_method: str | None = typer.Option(
        None, "--reference-method",
        help="Integrator of the reference (default auto: Rodas4 if the damped model is stiff, else compiled DOP853)."),
    repeats: int = typer.Option(3, "--repeats", help="Runs per case; the median wall time is reported."),
    budget: float | None = typer.Option(None, "--budget", help="Stop a case after this many seconds (reported)."),
    out: Path = typer.Option(Path("out"), "--out", help="Directory for the table, CSV and figures."),
) -> None:
    """Order-reduction study: full TGM(N), TGM(k) and AIM(k of N) against a converged reference."""
    from .simulation.simulate import METHODS
    from .studies.reduction import reduction_study

    with _user_errors():
        sc = Scenario.from_toml(scenario)
        if sc.is_inverse:
            raise ValueError(f"{scenario}: the reduction study needs forward dynamics ([input] torques)")
        ms = [m.strip() for m in methods.split(",") if m.strip()]
        bad = [m for m in ms if m not in METHODS]
        if bad or not ms:
            raise ValueError(f"--methods {methods!r} is not allowed; expected some of {', '.join(METHODS)}")
        if repeats < 1:
            raise ValueError(f"--repeats {repeats} is not allowed; expected >= 1")
        if budget is not None and not (np.isfinite(budget) and budget > 0):
            raise ValueError(f"--budget {budget} is not allowed; expected a number of seconds > 0")
        if t_end is not None and not (np.isfinite(t_end) and t_end > sc.simulation.t_start):
            raise ValueError(f"--t-end {t_end} is not allowed; expected > t_start = {sc.simulation.t_start}")
        Ns, ks = _int_list(modes, "modes"), _int_list(keep, "keep")
        too_big = [k for k in ks if k >= max(Ns)]
        if too_big:
            raise ValueError(f"--keep {keep!r} is not allowed: k = {too_big[0]} is not smaller than the largest "
                             f"mode count --modes {max(Ns)}; expected kept modes k < N")
        console = _console()
        skipped = [(k, N) for N in Ns for k in ks if k >= N]
        if skipped:
            console.print("not run (k must be < N): " + ", ".join(f"k = {k} with N = {N}" for k, N in skipped),
                          style="yellow")
        if not 0 < reference_rtol < 1e-3:
            raise ValueError(f"--reference-rtol {reference_rtol} is not allowed; expected 0 < rtol < 1e-3")
        if reference_method is not None and reference_method not in METHODS:
            raise ValueError(f"--reference-method {reference_method!r} is not allowed; expected one of "
                             f"{', '.join(METHODS)}")
        study = reduction_study(sc, modes=Ns, keep=ks, methods=ms, reference_modes=reference_modes,
                                reference_method=reference_method, reference_rtol=reference_rtol, repeats=repeats,
                                budget=budget, t_end=t_end, log=lambda m: console.print(m, style="dim"))
        console.print(study.to_markdown())
        for p in write_study(study, out):
            console.print(f"wrote {p}")


# =========================================================================== linearize


def linear_table(lm) -> Table:
    """The modes of a linear model: frequency (Hz), damping ratio, rigid-body modes marked."""
    t = Table(title=f"modes of {lm.model}, joints {lm.joints}, θ = {', '.join(f'{v:g}' for v in lm.theta)} rad"
              + (f", ω = {', '.join(f'{v:g}' for v in lm.omega)} rad/s" if np.any(lm.omega) else ""),
              title_justify="left")
    for h in ("mode", "f (Hz)", "ζ", ""):
        t.add_column(h, justify="right")
    for k, m in enumerate(lm.modes()):
        t.add_row(str(k + 1), "0" if m.rigid else f"{m.frequency_hz:.6g}", "-" if m.rigid else f"{m.damping_ratio:.4g}",
                  "rigid-body" if m.rigid else "")
    return t


@app.command()
def linearize(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    theta: Annotated[
        str | None, typer.Option("--theta", help="Joint angles θ1,θ2,... (rad); default the scenario's initial angles.")
    ] = None,
    omega: Annotated[
        str | None, typer.Option("--omega", help="Joint rates (rad/s) of a steady spin of joint 1, e.g. 30,0.")
    ] = None,
    joints: Annotated[str, typer.Option("--joints", help="free (torque inputs) or clamped.")] = "free",
    json_output: Annotated[bool, typer.Option("--json", help="Print the frequencies as JSON.")] = False,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Directory for frequencies_vs_theta.png (arms of 2+ links) and bode.png."),
    ] = None,
) -> None:
    """Linear model about a configuration: natural frequencies, damping ratios, Bode plots."""
    from .analysis import linearize as lin
    from .io import check_output_directory

    with _user_errors():
        if joints not in ("free", "clamped"):
            raise ValueError(f"--joints {joints!r} is not allowed; expected free or clamped")
        if plot is not None:
            check_output_directory(plot, "--plot")
        sc = Scenario.from_toml(scenario_file)
        n = sc.arm.n_links
        th = parse_theta(theta, n) if theta is not None else np.asarray(sc.initial.get("theta") or [0.0] * n, float)
        om = parse_theta(omega, n) if omega is not None else None
        model = sc.model()
        lm = lin(model, th, om, joints=joints, outputs=sc.output_map(model))
        written = _linear_plots(sc, model, lm, plot) if plot is not None else []
    zeros = _tip_zeros(lm)
    if json_output:
        data = lm.to_json()
        if zeros is not None:
            data["tip_zeros"] = {"path": zeros[0], "zeros": [[z.real, z.imag] for z in zeros[1]]}
        typer.echo(json.dumps(data))
        return
    console = _console()
    console.print(linear_table(lm))
    if zeros is not None:
        rhp = [z for z in zeros[1] if z.real > 1e-9 * max(1.0, abs(z))]
        shown = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in zeros[1][:6])
        console.print(f"zeros of {zeros[0]} (1/s): {shown}" + (
            f"; {len(rhp)} in the right half-plane: the tip output is non-minimum phase" if rhp else ""))
    for path in written:
        console.print(f"wrote {path}")


def _tip_zeros(lm):
    """("tau_n → y_tip_n", zeros) of the last joint's torque to the end effector's y (free joints only)."""
    n = lm.theta.size
    if lm.joints == "clamped" or f"y_tip_{n}" not in lm.output_labels:
        return None
    path = f"tau_{n} → y_tip_{n}"
    return path, lm.zeros(f"y_tip_{n}", f"tau_{n}")


def _payload_plot(sc, model, lm, path: Path) -> Path:
    """The first flexible frequencies over the payload (tip mass of the last flexible link, 0 to twice the arm's)."""
    import dataclasses

    from .analysis import linearize as lin
    from .equations.model import Model
    from .plots import plot_frequencies_vs_angle

    j = sc.arm.flexible_indices[-1]
    nominal = sc.arm.links[j].tip_mass
    masses = np.linspace(0.0, 2 * nominal if nominal > 0 else 1.0, 11)
    rows = []
    for mass in masses:
        links = list(sc.arm.links)
        links[j] = dataclasses.replace(links[j], tip_mass=float(mass))
        arm = sc.arm.replace(links=tuple(links))
        rows.append(lin(Model(arm), lm.theta, lm.omega, joints=lm.joints if lm.joints != "pd" else "free")
                    .frequencies_hz[:3])
    k = min(len(r) for r in rows)
    return plot_frequencies_vs_angle(masses, {"full model": np.array([r[:k] for r in rows])}, path,
                                     title=f"{sc.name}: natural frequencies vs payload (link {j + 1} tip mass, θ = "
                                     f"{', '.join(f'{v:.3g}' for v in lm.theta)} rad)", joint=0,
                                     xlabel="payload (kg)")


def _linear_plots(sc, model, lm, directory: Path) -> list[Path]:
    """frequencies_vs_theta.png (the last joint swept over [0, π]) and bode.png (torque → tip and joint)."""
    from .analysis import linearize as lin
    from .equations.model import Model
    from .plots import plot_bode, plot_frequencies_vs_angle

    directory.mkdir(parents=True, exist_ok=True)
    written = []
    models = {model.describe(): model}
    if model is not model.full:
        models[model.full.describe()] = model.full
    n = sc.arm.n_links
    last = n
    flex = [i + 1 for i in sc.arm.flexible_indices]
    if n >= 2:
        angles = np.linspace(0.0, np.pi, 13)
        freqs = {}
        for label, m in models.items():
            rows = []
            for a in angles:
                th = lm.theta.copy()
                th[last - 1] = a
                rows.append(lin(m, th, lm.omega, joints=lm.joints if lm.joints != "pd" else "free").frequencies_hz[:3])
            k = min(len(r) for r in rows)
            freqs[label] = np.array([r[:k] for r in rows])
        clamped = lin(Model(sc.arm), lm.theta, joints="clamped").frequencies_hz[:3]
        written.append(plot_frequencies_vs_angle(angles, freqs, directory / "frequencies_vs_theta.png",
                                                 title=f"{sc.name}: natural frequencies vs θ{last}", joint=last,
                                                 clamped=clamped))
    if flex:
        written.append(_payload_plot(sc, model, lm, directory / "frequencies_vs_payload.png"))
    if lm.joints != "clamped" and flex:
        f = np.logspace(-1, np.log10(max(5 * max(lm.frequencies_hz[:2] or [10.0]), 10.0)), 400)
        pairs = [(f"tau_{last}", f"w_tip_{flex[-1]}"), (f"tau_{last}", f"theta_{last}")]
        responses = {}
        for label, m in models.items():
            lmm = lin(m, lm.theta, lm.omega, joints="free")
            responses[label] = {f"{i} → {o}": lmm.frequency_response(f, output=o, input=i) for i, o in pairs}
        written.append(plot_bode(f, responses, directory / "bode.png", title=f"{sc.name}: θ = "
                                 f"{', '.join(f'{v:.3g}' for v in lm.theta)} rad"))
    return written


# =========================================================================== control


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
    head.add_row("success", "yes" if report.result.success else Text("no", style="red"))
    rows = Table(title="closed loop on the plant", title_justify="left")
    cols = [("", report.metrics)] + ([("PD, equal bandwidth", report.baseline_metrics)] if report.baseline_metrics else [])
    rows.add_column("quantity")
    for name, _ in cols:
        rows.add_column(name or report.settings.type, justify="right")
    keys: list[tuple[str, str, str]] = []
    for k, v in report.metrics.items():
        if isinstance(v, dict):
            for kk in v:
                keys.append((k, kk, f"{k} {kk}"))
    for k, kk, label in keys:
        rows.add_row(label, *[f"{m.get(k, {}).get(kk, float('nan')):.4g}" for _, m in cols])
    return [head, rows]


@app.command()
def control(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file with [controller].")],
    json_output: Annotated[bool, typer.Option("--json", help="Print the design and metrics as JSON.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for control.png.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")] = False,
) -> None:
    """Design the scenario's [controller] on its model and check it on the full nonlinear arm."""
    from .control.experiment import run_controller
    from .io import check_output_directory

    with _user_errors():
        if plot is not None:
            check_output_directory(plot, "--plot")
        sc = Scenario.from_toml(scenario_file)
        if sc.controller is None:
            raise ValueError(f"{scenario_file}: no [controller] table")
        _progress_logging(quiet)
        report = run_controller(sc, progress=False if quiet else True)
        report.result.attrs["scenario"] = sc.name
        written = []
        if plot is not None:
            from .plots import plot_control

            plot.mkdir(parents=True, exist_ok=True)
            written.append(plot_control(report, plot / "control.png"))
    if json_output:
        typer.echo(json.dumps(report.to_json(), default=lambda c: [c.real, c.imag] if isinstance(c, complex) else str(c)))
    else:
        console = _console()
        for table in control_tables(report):
            console.print(table)
        for path in written:
            console.print(f"wrote {path}")
    if not report.result.success:
        typer.echo(f"closed-loop simulation failed: {report.result.message}", err=True)
        raise typer.Exit(1)


# =========================================================================== measurements


def _log_for(sc, log_file: Path, offset: float):
    """The log, its bridge voltages converted to strain by the scenario's sensors."""
    from .measurements import read_log, to_strain

    return to_strain(read_log(log_file), sc.sensors)


@app.command()
def compare(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    log_file: Annotated[Path, typer.Argument(metavar="LOG.csv", help="Log: CSV or NetCDF with 't' and sensor columns.")],
    offset: Annotated[float, typer.Option("--offset", help="Log time of the model's t = 0 (s).")] = 0.0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for compare.png.")] = None,
) -> None:
    """Compare a scenario's simulation with a measured log, sensor by sensor."""
    from .io import check_output_directory
    from .measurements import compare as cmp_fn

    with _user_errors():
        if plot is not None:
            check_output_directory(plot, "--plot")
        if not np.isfinite(offset):
            raise ValueError(f"--offset {offset} is not allowed; expected a finite time (s)")
        sc = Scenario.from_toml(scenario_file)
        log = _log_for(sc, log_file, offset)
        result = sc.run()
        cmp = cmp_fn(result, log, offset=offset)
        written = []
        if plot is not None:
            from .plots import plot_log_comparison

            plot.mkdir(parents=True, exist_ok=True)
            written.append(plot_log_comparison(cmp, plot / "compare.png", title=f"{sc.name} against {log_file.name}"))
    if json_output:
        typer.echo(json.dumps(cmp.to_json()))
        return
    console = _console()
    t = Table(title=f"{sc.name} against {log_file}", title_justify="left")
    for h in ("sensor", "samples", "RMS", "max", "NRMS", "fit %", "f log (Hz)", "f model (Hz)", "ζ log", "ζ model"):
        t.add_column(h, justify="right")
    for name, m in cmp.metrics.items():
        t.add_row(name, str(m["samples"]), f"{m['rms']:.4g}", f"{m['max']:.4g}", f"{m['nrms']:.4g}",
                  f"{m['fit_percent']:.3f}", f"{m['frequency_hz']:.4g}", f"{m['model_frequency_hz']:.4g}",
                  f"{m['damping_ratio']:.3g}", f"{m['model_damping_ratio']:.3g}")
    console.print(t)
    dropped = {k: v for k, v in cmp.dropped.items() if v}
    if dropped:
        console.print("missing samples dropped: " + ", ".join(f"{k} {v}" for k, v in dropped.items()))
    for path in written:
        console.print(f"wrote {path}")


@app.command()
def identify(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    log_file: Annotated[Path, typer.Argument(metavar="LOG.csv", help="Log: CSV or NetCDF with 't' and sensor columns.")],
    fit: Annotated[str, typer.Option("--fit", help="Parameters, comma-separated: link<i>.<field> or arm.gravity.")],
    offset: Annotated[float, typer.Option("--offset", help="Log time of the model's t = 0 (s).")] = 0.0,
    noise: Annotated[
        str | None, typer.Option("--noise", help="Noise levels σ of sensors, e.g. sg1=1e-6,tip=1e-5 (default: "
                                 "estimated from the log).")
    ] = None,
    json_output: Annotated[bool, typer.Option("--json", help="Print the fit as JSON.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for identify.png.")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write the fitted scenario (TOML).")] = None,
) -> None:
    """Fit a scenario's parameters to a log: values, standard errors, 95 % intervals, correlations."""
    from .io import check_output_directory, check_output_path
    from .measurements import compare as cmp_fn, identify as fit_fn, write_fitted

    with _user_errors():
        if plot is not None:
            check_output_directory(plot, "--plot")
        if out is not None and Path(out).suffix.lower() != ".toml":
            raise ValueError(f"--out {str(out)!r}: the extension must be .toml")
        if out is not None:
            check_output_path(Path(out).with_suffix(".csv"), "csv", "--out")  # the directory exists and is writable
        sc = Scenario.from_toml(scenario_file)
        log = _log_for(sc, log_file, offset)
        sig = {}
        for part in (noise or "").split(","):
            if not part.strip():
                continue
            name, _, value = part.partition("=")
            try:
                sig[name.strip()] = float(value)
            except ValueError:
                sig[name.strip()] = float("nan")
            if not (np.isfinite(sig[name.strip()]) and sig[name.strip()] > 0):
                raise ValueError(f"--noise {noise!r} is not allowed; expected name=σ pairs with σ > 0")
        res = fit_fn(sc, log, [p for p in fit.split(",") if p.strip()], offset=offset, noise=sig or None)
        written = []
        if out is not None:
            text = write_fitted(Path(scenario_file).read_text(), res.parameters, res.values)
            with atomic_path(out) as tmp:
                tmp.write_text(text)
            written.append(Path(out))
        if plot is not None:
            from .plots import plot_log_comparison

            plot.mkdir(parents=True, exist_ok=True)
            before = cmp_fn(sc.run(), log, offset=offset, modes=False)
            after = cmp_fn(res.fitted.run(), log, offset=offset, modes=False)
            written.append(plot_log_comparison(before, plot / "identify.png", fitted=after,
                                               title=f"{sc.name}: the scenario and the fit against {log_file.name}"))
    if json_output:
        typer.echo(json.dumps(res.to_json()))
    else:
        console = _console()
        t = Table(title=f"fit of {sc.name} to {log_file} ({res.evaluations} simulations, {res.wall_time:.1f} s)",
                  title_justify="left")
        for h in ("parameter", "start", "fitted", "std. error", "95 % interval"):
            t.add_column(h, justify="right")
        for p, v, se, (a, b) in zip(res.parameters, res.values, res.stderr, res.ci95):
            t.add_row(p.name, f"{p.start:.6g}", f"{v:.6g}", f"{se:.3g}", f"[{a:.6g}, {b:.6g}]")
        console.print(t)
        r = Table(title="residual RMS per sensor", title_justify="left")
        for h in ("sensor", "noise σ", "before", "after"):
            r.add_column(h, justify="right")
        for name in res.residual_rms_after:
            r.add_row(name, f"{res.noise[name]:.3g}", f"{res.residual_rms_before[name]:.4g}",
                      f"{res.residual_rms_after[name]:.4g}")
        console.print(r)
        for w in res.warnings:
            console.print(Text("warning: ", style="yellow") + Text(w))
        console.print(f"{'converged' if res.success else 'not converged'}: {res.message}")
        for path in written:
            console.print(f"wrote {path}")
    if not res.success:
        raise typer.Exit(1)


# =========================================================================== sweep


@app.command()
def sweep(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    vary: Annotated[list[str], typer.Option("--vary", help="name=start:stop:count or name=v1,v2,... (repeat).")],
    out: Annotated[Path, typer.Option("--out", help="The results' Zarr store (e.g. run.zarr).")],
    sample: Annotated[str | None, typer.Option("--sample", help="lhs:N, a Latin hypercube over the --vary ranges.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of --sample.")] = 0,
    metrics: Annotated[str, typer.Option("--metrics", help="Comma-separated: " + ", ".join(
        ("peak_tip", "final_tip", "rms_tip", "settling_time", "final_theta", "f1", "modes")) + ".")] = "peak_tip,f1",
    workers: Annotated[int | None, typer.Option("--workers", help="Workers of the local cluster (default: the cores).")] = None,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Address of a running Dask scheduler.")] = None,
    batch: Annotated[int, typer.Option("--batch", help="Cases per task.")] = 64,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for a figure per metric.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")] = False,
) -> None:
    """Run a scenario over a grid or sample of parameters on Dask; resumable (run the same command again)."""
    from .io import check_output_directory
    from .sweep.run import METRICS, SweepSpec, case_values, metric_names, open as open_sweep, parse_vary, run_sweep

    with _user_errors():
        if not out.suffix == ".zarr":
            raise ValueError(f"--out {str(out)!r}: the extension must be .zarr")
        check_output_directory(out, "--out")
        if plot is not None:
            check_output_directory(plot, "--plot")
        if batch < 1:
            raise ValueError(f"--batch {batch} is not allowed; expected an integer >= 1")
        if workers is not None and workers < 1:
            raise ValueError(f"--workers {workers} is not allowed; expected an integer >= 1")
        ms = tuple(m.strip() for m in metrics.split(",") if m.strip())
        bad = [m for m in ms if m not in METRICS]
        if bad or not ms:
            raise ValueError(f"--metrics {metrics!r} is not allowed; expected some of {', '.join(METRICS)}")
        sc = Scenario.from_toml(scenario_file)
        parsed = [parse_vary(v) for v in vary]
        names = tuple(n for n, _ in parsed)
        from .measurements.identify import parse_parameters

        parse_parameters([n for n in names if not n.startswith("initial.theta_")], sc.arm)  # names checked now
        for n in names:
            if n.startswith("initial.theta_") and not (n[14:].isdigit() and 1 <= int(n[14:]) <= sc.arm.n_links):
                raise ValueError(f"--vary {n!r}: expected initial.theta_<joint>, joints 1..{sc.arm.n_links}")
        axes = [a for _, a in parsed]
        values, sampling = case_values(axes, sample, seed)
        spec = SweepSpec(names=names, values=values, metrics=ms, grid=None if sample else tuple(axes),
                         sampling=sampling, batch=batch)
        _progress_logging(quiet)
        start = time.perf_counter()
        summary = run_sweep(scenario_file, spec, out, workers=workers, scheduler=scheduler, progress=not quiet)
        wall = time.perf_counter() - start
        ds = open_sweep(out)
        written = []
        if plot is not None:
            from .plots import plot_sweep

            plot.mkdir(parents=True, exist_ok=True)
            for m in metric_names(sc, ms):
                written.append(plot_sweep(ds, m, plot / f"sweep_{m}.png"))
    console = _console()
    console.print(f"{summary['cases']} cases ({summary['computed']} computed now"
                  + (", resumed" if summary["resumed"] else "") + f") in {wall:.1f} s; "
                  f"{summary['failed']} failed; wrote {out}")
    failures = json.loads(ds.attrs.get("failures", "{}"))
    for k, msg in list(failures.items())[:5]:
        console.print(Text(f"case {k}: ", style="yellow") + Text(msg))
    for path in written:
        console.print(f"wrote {path}")


# =========================================================================== validate


def _float_list(text: str, name: str) -> list[float]:
    try:
        vals = [float(p) for p in str(text).split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated numbers > 0") from None
    if not vals or any(not (np.isfinite(v) and v > 0) for v in vals):
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated numbers > 0")
    return vals


@app.command()
def validate(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file (forward dynamics).")],
    t_end: Annotated[float | None, typer.Option("--t-end", help="Shorten the scenario's time span (s).")] = None,
    elements: Annotated[int, typer.Option("--elements", help="ANCF cable elements per flexible link.")] = 16,
    step: Annotated[float, typer.Option("--step", help="Generalized-alpha time step (s).")] = 2.5e-4,
    modes: Annotated[str, typer.Option("--modes", help="flexarm mode counts to compare, comma-separated.")] = "1,2,3,5",
    axial_stiffness: Annotated[
        str | None,
        typer.Option("--axial-stiffness", help="EA (N) per flexible link, comma-separated; default: the example's "
                     "bar, else EA/EI = 1e5 1/m^2."),
    ] = None,
    convergence: Annotated[
        bool, typer.Option("--convergence", help="Also run Exudyn at 1/4 and 1/2 of the elements with 4x and 2x the step.")
    ] = False,
    dt_output: Annotated[
        float | None, typer.Option("--dt", help="Output spacing of the comparison (s); default the scenario's, else 0.01.")
    ] = None,
    richardson: Annotated[
        bool, typer.Option("--richardson", help="Compare against the Richardson extrapolation of Exudyn at 2x and 1x the step.")
    ] = False,
    out: Annotated[Path, typer.Option("--out", help="Directory for the table (Markdown), CSV and overlay plot.")] = Path(
        "out/validate"
    ),
) -> None:
    """Compare flexarm (several mode counts) with an independent Exudyn ANCF finite-element model."""
    from .validation.exudyn_peer import (
        compare_scenario,
        convergence_markdown,
        convergence_study,
        peer_from_scenario,
        plot_comparison,
        richardson as extrapolate,
        write_comparison_csv,
    )

    console = _console()
    with _user_errors():
        try:
            import exudyn  # noqa: F401
        except ImportError:
            raise ValueError("flexarm validate needs the 'exudyn' package (pip install 'exudyn>=1.9,<2')") from None
        sc = Scenario.from_toml(scenario_file)
        if sc.is_inverse:
            raise ValueError(f"{scenario_file}: validate needs forward dynamics ([input] torques)")
        if not sc.arm.flexible_indices:
            raise ValueError(f"{scenario_file}: the arm has no flexible link")
        if t_end is not None and not (np.isfinite(t_end) and t_end > sc.simulation.t_start):
            raise ValueError(f"--t-end {t_end} is not allowed; expected > t_start = {sc.simulation.t_start}")
        if elements < 1:
            raise ValueError(f"--elements {elements} is not allowed; expected an integer >= 1")
        if not (np.isfinite(step) and step > 0):
            raise ValueError(f"--step {step} is not allowed; expected a number of seconds > 0")
        if dt_output is None:
            dt_output = sc.simulation.dt_output or 0.01
        if not (np.isfinite(dt_output) and dt_output >= step):
            raise ValueError(f"--dt {dt_output} is not allowed; expected a number of seconds >= --step")
        ms = _int_list(modes, "modes")
        ea = None
        if axial_stiffness is not None:
            ea = _float_list(axial_stiffness, "axial-stiffness")
            if len(ea) != len(sc.arm.flexible_indices):
                raise ValueError(f"--axial-stiffness {axial_stiffness!r} is not allowed; expected "
                                 f"{len(sc.arm.flexible_indices)} values, one per flexible link")
        span = sc.simulation.t_end if t_end is None else t_end
        md = []
        peer = None
        if convergence:
            levels = [(max(1, elements // 4), 4 * step), (max(1, elements // 2), 2 * step), (elements, step)]
            lv = convergence_study(sc, elements=[e for e, _ in levels], steps=[h for _, h in levels], t_end=span,
                                   dt_output=dt_output, axial_stiffness=ea,
                                   log=lambda m: console.print(m, style="dim"))
            md.append(convergence_markdown(sc.name, lv))
            peer = lv[-1]["result"]
        if richardson:
            t_out = np.round(np.arange(0.0, span + 0.5 * dt_output, dt_output), 12).clip(max=span)
            fine = peer or peer_from_scenario(sc, t_end=span, t_eval=t_out, n_elements=elements, step=step,
                                              axial_stiffness=ea)
            coarse = peer_from_scenario(sc, t_end=span, t_eval=t_out, n_elements=elements, step=2 * step,
                                        axial_stiffness=ea)
            peer = extrapolate(coarse, fine)
            removed = ", ".join(f"{k} {100 * v:.3g} %" for k, v in peer.settings["step_error_removed"].items())
            md.append(f"Richardson extrapolation of h = {2 * step:g} and {step:g} s; step error of the finer run "
                      f"(RMS / range): {removed}\n")
        cmp = compare_scenario(sc, modes=ms, t_end=span, dt_output=dt_output, peer=peer, n_elements=elements,
                               step=step, axial_stiffness=ea)
        if not cmp.peer.success:
            raise ValueError(f"{scenario_file}: the Exudyn run did not reach t_end = {span:g} s")
        md.append(cmp.to_markdown())
        text = "\n".join(md)
        stem = Path(out) / f"validate_{sc.name}"
        written = []
        with atomic_path(f"{stem}.md") as tmp:
            tmp.write_text(text)
        written.append(Path(f"{stem}.md"))
        written.append(write_comparison_csv(cmp, f"{stem}.csv"))
        written.append(plot_comparison(cmp, f"{stem}.png"))
    typer.echo(text)  # Markdown tables, unwrapped
    for path in written:
        console.print(f"wrote {path}")


def main() -> None:
    """Console-script entry point (``flexarm``)."""
    app(prog_name="flexarm")


if __name__ == "__main__":
    main()
