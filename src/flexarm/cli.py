"""Command line interface: ``flexarm modes``, ``simulate``, ``reduce``, ``control``, ``plan``, ``validate``, ….

Errors in the user's input (arm or scenario files, options) are reported as ONE line
``error: <message>`` on stderr with exit status 2, never a traceback. A simulation that fails
(diverges, the integrator gives up) still writes what it computed and exits with status 1.
"""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Iterator, NoReturn

import typer

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray
    from rich.console import Console

__all__ = ["app", "main", "parse_theta"]

app = typer.Typer(
    name="flexarm",
    help="Dynamics, order reduction and control of planar flexible-link robot arms: beam modes, simulation, "
         "TGM/AIM reduction, linear models and control, measurements, sweeps, validation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,  # help texts are plain: "[arm]" is a TOML table, not markup
)

#: Exceptions that are the user's to fix: reported as one line, exit status 2. Every input error of flexarm
#: (DescriptionError, ScenarioError, InputError, ExpressionError, SensorError, ...) is a ValueError.
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError)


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
    try:
        yield
    except typer.Exit:
        raise
    except USER_ERRORS as exc:
        _fail(_one_line(exc))
    except BaseException as exc:
        monitor = sys.modules.get("flexarm.simulation.monitor")  # only a run that started can be stopped
        if monitor is not None and isinstance(exc, (monitor.Interrupted, monitor.Terminated)):
            what = exc.result.message if exc.result.interrupted else "a run reached its end as the signal came"
            typer.echo(f"stopped: {what}; nothing more was computed", err=True)
            raise typer.Exit(143 if isinstance(exc, monitor.Terminated) else 130) from None
        if isinstance(exc, KeyboardInterrupt):  # outside a run's own handling (a design, a model being built)
            # (before any run, or a second Ctrl-C: what was written before it is whole, each file written atomically)
            typer.echo("stopped: interrupted (SIGINT); nothing more written", err=True)
            raise typer.Exit(130) from None
        raise


def _console() -> "Console | _PlainConsole":
    """A console that prints text as it is: no markup, so "[inf]" or "[arm]" in a message survive. When stdout is
    not a terminal (a pipe, a file), tables are plain columns at their full width: no box, nothing cut to "…"."""
    from rich.console import Console

    if sys.stdout.isatty():
        return Console(highlight=False, markup=False)
    return _PlainConsole(Console(highlight=False, markup=False, width=100_000, no_color=True, soft_wrap=True))


class _PlainConsole:
    """``print`` as rich's, tables without their box (columns separated by spaces) and never truncated."""

    def __init__(self, console) -> None:
        self._c = console

    def print(self, obj: Any = "", *args: Any, **kw: Any) -> None:
        from rich import box
        from rich.table import Table

        if isinstance(obj, Table):
            obj.box = box.SIMPLE_HEAD if obj.show_header else None
            obj.expand = False
        self._c.print(obj, *args, **kw)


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
    """Dynamics, order reduction and control of planar flexible-link robot arms."""


def _scenario(path: Path):
    """The scenario in ``path``, read and checked. The file is parsed as TOML first, so that a missing or
    malformed file is refused before the simulation layers are imported."""

    from .description import load_toml
    load_toml(path)
    from .scenario import Scenario

    return Scenario.from_toml(path)


def _json(data, **kw) -> str:
    """``json.dumps`` of ``data`` with its non-finite numbers as null: JSON has no NaN or infinity, and a bare NaN
    is not JSON that other tools read."""

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, complex):  # (as [re, im])
            return [clean(x.real), clean(x.imag)]
        if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):  # NumPy arrays and scalars
            return clean(x.tolist())
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(data), allow_nan=False, **kw)


# =========================================================================== modes


def parse_theta(text: str, n: int, option: str = "--theta", what: str = "joint angles (rad)") -> NDArray[np.float64]:
    """Joint angles from ``"θ1,θ2,..."``: ``n`` numbers or constant expressions (``pi/2``), in rad (or, with
    ``option``/``what``, another per-joint list such as ``--omega``'s rates)."""
    import numpy as np

    from .inputs.expr import ExpressionError, parse

    expected = f"expected {n} comma-separated {what}, e.g. {','.join(['0'] * n)}"
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != n or any(not p for p in parts):
        raise ValueError(f"{option} {text!r} is not allowed; {expected}")
    out = []
    for p in parts:
        try:
            expr = parse(p)
        except ExpressionError:
            expr = None
        value = expr(0.0) if expr is not None and expr.is_constant() else float("nan")
        if not math.isfinite(value):  # an angle is a number or a constant expression: pi and e, no t
            raise ValueError(f"{option} {text!r} is not allowed: {p!r} is not a number or a constant expression "
                             f"(numbers, pi, e, + - * / ^ and functions such as sqrt); {expected}")
        out.append(float(value))
    return np.asarray(out)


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
        from .description import Arm
        from .io import check_output_directory

        if plot is not None:  # (as simulate's: the folder, or a new one in an existing folder)
            check_output_directory(plot, "--plot")
        arm = Arm.from_toml(arm_file)
        if n_modes is not None:
            if not 1 <= n_modes <= 40:  # (the registry's range of a link's modes)
                raise ValueError(f"--modes {n_modes} is not allowed; expected an integer from 1 to 40")
            arm = arm.with_modes(n_modes)
        if not arm.flexible_indices:
            raise ValueError(f"{arm_file}: the arm has no flexible link")
        if payload is not None:
            if theta is not None:
                raise ValueError("--theta cannot be combined with --payload (the study sweeps the outer joint angles)")
            _payload_command(arm, arm_file, payload, plot, json_output)
            return
        th = parse_theta(theta, arm.n_links) if theta is not None else None
        from .modes.loads import link_modes
        found = link_modes(arm, th)
        from .report import mode_plot_title, modes_json, modes_tables
        written = []
        if plot is not None:
            from .plots import plot_mode_shapes

            for i, bm in found.items():
                written.append(Path(plot) / f"modes_link{i + 1}.png")
                plot_mode_shapes(bm, written[-1], title=mode_plot_title(arm, i, bm, Path(arm_file).stem))
        if json_output:
            typer.echo(_json(modes_json(found)))
            return
        console = _console()
        if th is not None:
            console.print(f"joint angles θ = {', '.join(f'{v:g}' for v in th)} rad")
        for table in modes_tables(arm, found):
            console.print(table)
        for p in written:
            console.print(f"wrote {p}")


def _payload_command(arm: Arm, arm_file: Path, spec: str, plot: Path | None, json_output: bool) -> None:

    from .studies.payload import parse_payloads, payload_study
    payloads = parse_payloads(spec)
    study = payload_study(arm, payloads, name=Path(arm_file).stem)
    if plot is not None:
        from .plots import plot_payload_study

        plot_payload_study(study, Path(plot) / "payload.png")
    if json_output:
        typer.echo(_json(study.to_dict()))
        return
    console = _console()
    from .report import payload_table
    console.print(payload_table(study))
    if plot is not None:
        console.print(f"payload plot written to {Path(plot) / 'payload.png'}")


# =========================================================================== simulate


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
        typer.Option("--plot", help="Directory for joints.png, tip_deflection.png, torques.png, snapshots.png and, "
                     "with sensors, sensors.png."),
    ] = None,
    animate: Annotated[
        Path | None, typer.Option("--animate", help="Write an animation of the moving arm (.gif; .mp4 with ffmpeg).")
    ] = None,
    frames: Annotated[int | None, typer.Option("--frames", help="Frames of the --animate animation (1..100; "
                                                                  "default 100).")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")] = False,
    progress: Annotated[
        bool, typer.Option("--progress", help="Progress as a line every few seconds on stderr, even in a terminal.")
    ] = False,
) -> None:
    """Simulate a scenario (forward or inverse dynamics) and summarize the run.

    Ctrl-C or SIGTERM stops the run cleanly: what was computed is written, marked interrupted, and the
    exit status is 130 (143 for SIGTERM). A failed run writes what it computed and exits with 1.
    """
    from rich.text import Text
    from .io import check_output_directory, check_output_path, write_csv, write_netcdf
    from .simulation.monitor import StopSignals

    console = _console()
    # a signal after the run (while its results are written) or in its last stretch stops the command once they
    # are written, as one during the run does
    with _user_errors(), StopSignals() as stop:
        if frames is not None and animate is None:
            raise ValueError(f"--frames {frames}: it sets the frames of --animate, which is not given")
        frames = 100 if frames is None else frames
        if not 1 <= frames <= 100:
            raise ValueError(f"--frames {frames} is not allowed; expected an integer from 1 to 100")
        if quiet and progress:
            raise ValueError("--quiet and --progress cannot be combined")
        for path, kind, option in ((out, "netcdf", "--out"), (csv, "csv", "--csv"), (animate, "animation", "--animate")):
            if path is not None:
                check_output_path(path, kind, option, record=kind == "csv")  # (write_csv writes its run record too)
        if animate is not None:
            _animation_writer(animate)
        if plot is not None:
            check_output_directory(plot, "--plot")
        sc = _scenario(scenario_file)
        _progress_logging(quiet)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = sc.run(progress=False if quiet else ("lines" if progress else True), on_signal="return")
        written: list[Path] = []
        failed: list[str] = []
        nothing = result.t.size <= 1 and not result.success
        if nothing and (out or csv or plot or animate):
            console.print(f"nothing written: the run computed nothing past t = {sc.simulation.t_start:g} s",
                          style="yellow")
        else:
            # each output is written on its own: one that cannot be written (a full disk, a path that refuses
            # files) is reported at the end, and the others are still written
            def attempt(option: str, path, write) -> None:
                try:
                    got = write()
                except OSError as exc:
                    failed.append(f"{option} {str(path)!r}: {exc.strerror or exc}")
                    return
                written.extend(got if isinstance(got, list) else [got])

            if out is not None:
                attempt("--out", out, lambda: write_netcdf(result, out, scenario=sc.name, source=str(scenario_file),
                                                           scenario_toml=Path(scenario_file).read_text()))
            if csv is not None:
                from .io import sidecar_path

                attempt("--csv", csv, lambda: [write_csv(result, csv, scenario=sc.name, source=str(scenario_file)),
                                               sidecar_path(csv)])
            if result.t.size >= 2:
                if plot is not None:
                    from .plots import plot_simulation

                    attempt("--plot", plot, lambda: plot_simulation(result, plot))
                if animate is not None:
                    from .animate import animate_result

                    attempt("--animate", animate, lambda: animate_result(result, animate, max_frames=frames))
            elif plot is not None or animate is not None:
                console.print("fewer than 2 output times: no plots or animation", style="yellow")
    from .report import simulation_tables
    for table in simulation_tables(result):
        console.print(table)
    notes = list(result.warnings)
    notes += [str(w.message) for w in caught if str(w.message) not in notes]
    for note in notes:
        console.print(Text("warning: ", style="yellow") + Text(note))
    for path in written:
        console.print(f"wrote {path}")
    if failed:
        typer.echo("error: not written: " + "; ".join(failed), err=True)
        raise typer.Exit(1)
    if result.interrupted:
        where = f"; results up to t = {result.t[-1]:.6g} s written to {', '.join(map(str, written))}" if written else ""
        typer.echo(f"simulation {result.message}{where}", err=True)
        raise typer.Exit(STOP_EXIT.get(result.attrs.get("stop_signal"), 130))
    late = result.attrs.get("stop_signal") or stop.stop_signal  # (the run had ended: it came at its end, or after)
    if not result.success:
        typer.echo(f"simulation failed: {' '.join(str(result.message).split())}", err=True)
        raise typer.Exit(STOP_EXIT.get(late, 130) if late else 1)
    if late:
        where = f"; its results are written to {', '.join(map(str, written))}" if written else ""
        typer.echo(f"stopped ({late}) after the run had reached its end{where}", err=True)
        raise typer.Exit(STOP_EXIT.get(late, 130))


# =========================================================================== reduce


def _int_list(text: str, name: str) -> list[int]:
    try:
        vals = [int(p) for p in str(text).split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated integers 1..40") from None
    if not vals or any(not 1 <= v <= 40 for v in vals):
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated integers 1..40")
    if len(set(vals)) != len(vals):  # (each case would run twice, its rows written twice)
        raise ValueError(f"--{name} {text!r} is not allowed: the values repeat; give each once")
    return vals


@app.command()
def reduce(
    scenario: Path = typer.Argument(..., help="Scenario TOML file (forward dynamics)."),
    modes: str = typer.Option("5,10", "--modes", help="Full model sizes N, comma-separated."),
    keep: str = typer.Option("1,2,3", "--keep", help="Kept modes k (< N), comma-separated."),
    methods: str = typer.Option("auto", "--methods", help="Integrators, comma-separated (auto, RK45-compiled, Radau, ...)."),
    t_end: float | None = typer.Option(None, "--t-end", help="Shorten the scenario's time span (s)."),
    reference_modes: int = typer.Option(20, "--reference-modes", help="Modes of the converged reference."),
    reference_rtol: float = typer.Option(1e-9, "--reference-rtol", help="Tolerance of the reference."),
    rtol: float = typer.Option(1e-9, "--rtol", help="Tolerance of the cases (atol = rtol·1e-3): tight enough that "
                               "the integration's error stays below the models' own."),
    reference_method: str | None = typer.Option(
        None, "--reference-method",
        help="Integrator of the reference (default auto: Rodas4 if the damped model is stiff, else compiled DOP853)."),
    repeats: int = typer.Option(3, "--repeats", help="Runs per case; the median wall time is reported."),
    budget: float | None = typer.Option(None, "--budget", help="Stop a case after this many seconds (reported)."),
    out: Path = typer.Option(Path("out"), "--out", help="Directory for the table, CSV and figures."),
) -> None:
    """Order-reduction study: full TGM(N), TGM(k) and AIM(k of N) against a converged reference."""
    with _user_errors():
        from .io import check_output_directory

        check_output_directory(out, "--out", parents=True)  # (the study's writer makes the missing levels)
    import numpy as np
    from .schema import MAX_MODES, METHODS

    with _user_errors():
        sc = _scenario(scenario)
        if sc.is_inverse:
            raise ValueError(f"{scenario}: the reduction study needs forward dynamics ([input] torques)")
        if not sc.arm.flexible_indices:
            raise ValueError(f"{scenario}: the arm has no flexible link (the study reduces a flexible link's modes)")
        ms = [m.strip() for m in methods.split(",") if m.strip()]
        bad = [m for m in ms if m not in METHODS]
        if bad or not ms:
            raise ValueError(f"--methods {methods!r} is not allowed; expected some of {', '.join(METHODS)}")
        if repeats < 1:
            raise ValueError(f"--repeats {repeats} is not allowed; expected >= 1")
        if budget is not None and not (math.isfinite(budget) and budget > 0):
            raise ValueError(f"--budget {budget} is not allowed; expected a number of seconds > 0")
        if t_end is not None and not (math.isfinite(t_end) and t_end > sc.simulation.t_start):
            raise ValueError(f"--t-end {t_end} is not allowed; expected > t_start = {sc.simulation.t_start}")
        Ns, ks = _int_list(modes, "modes"), _int_list(keep, "keep")
        too_big = [k for k in ks if k >= max(Ns)]
        if too_big:
            raise ValueError(f"--keep {keep!r} is not allowed: k = {too_big[0]} is not smaller than the largest "
                             f"mode count --modes {max(Ns)}; expected kept modes k < N")
        console = _console()
        skipped = [(k, N) for N in Ns for k in ks if k >= N]
        not_run = "not run (k must be < N): " + ", ".join(f"k = {k} with N = {N}" for k, N in skipped)
        if skipped:
            console.print(not_run, style="yellow")
        if not 0 < reference_rtol < 1e-3:
            raise ValueError(f"--reference-rtol {reference_rtol} is not allowed; expected 0 < rtol < 1e-3")
        if not 0 < rtol < 1e-3:
            raise ValueError(f"--rtol {rtol} is not allowed; expected 0 < rtol < 1e-3")
        if not 2 <= reference_modes <= MAX_MODES or reference_modes <= max(Ns):
            raise ValueError(f"--reference-modes {reference_modes} is not allowed; expected more modes than --modes' "
                             f"largest, {max(Ns)}, and at most {MAX_MODES}")
        if reference_method is not None and reference_method not in METHODS:
            raise ValueError(f"--reference-method {reference_method!r} is not allowed; expected one of "
                             f"{', '.join(METHODS)}")
        from .studies.reduction import reduction_study
        study = reduction_study(sc, modes=Ns, keep=ks, methods=ms, reference_modes=reference_modes,
                                reference_method=reference_method, reference_rtol=reference_rtol, rtol=rtol,
                                atol=rtol * 1e-3, repeats=repeats,
                                budget=budget, t_end=t_end, log=lambda m: console.print(m, style="dim"))
        console.print(study.to_markdown())
        if skipped:  # (again under the table: the first note has scrolled away during the study)
            console.print(not_run, style="yellow")
        from .report import write_study
        for p in write_study(study, out):
            console.print(f"wrote {p}")


# =========================================================================== equations


@app.command()
def equations(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    latex: Annotated[bool, typer.Option("--latex", help="LaTeX (default: plain SymPy expressions).")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="Write them to a file (.tex or .txt).")] = None,
) -> None:
    """Print M, h, K and D of a small arm's full model (at most 6 coordinates, second-order beam) in named symbols:
    θᵢ, eᵢₖ, the modal integrals as constants, with their values. It is the kernel's own code run on SymPy symbols."""
    with _user_errors():
        if out is not None:
            from .io import check_output_path

            check_output_path(out, "text", "--out")
        sc = _scenario(scenario_file)
        from .equations.model import Model
        from .equations.symbolic import symbolic_equations

        text = symbolic_equations(Model(sc.arm)).text(latex=latex)  # the full model of the scenario's arm
        if out is not None:
            from .io import atomic_path

            with atomic_path(out) as tmp:
                tmp.write_text(text)
    if out is None:
        typer.echo(text, nl=False)
    else:
        typer.echo(f"wrote {out}")


# =========================================================================== linearize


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
        typer.Option("--plot", help="Directory for frequencies_vs_theta.png (arms of 2+ links), "
                     "frequencies_vs_payload.png and bode.png."),
    ] = None,
) -> None:
    """Linear model about a configuration: natural frequencies, damping ratios, Bode plots."""
    import numpy as np
    from .io import check_output_directory

    with _user_errors():
        if joints not in ("free", "clamped"):
            raise ValueError(f"--joints {joints!r} is not allowed; expected free or clamped")
        if plot is not None:
            check_output_directory(plot, "--plot")
        sc = _scenario(scenario_file)
        n = sc.arm.n_links
        th = parse_theta(theta, n) if theta is not None else np.asarray(sc.initial.get("theta") or [0.0] * n, float)
        om = parse_theta(omega, n, "--omega", "joint rates (rad/s)") if omega is not None else None
        model = sc.model()
        from .analysis import linearize as lin
        from .studies.linear import linear_plots, tip_zeros

        lm = lin(model, th, om, joints=joints, outputs=sc.output_map(model))
        written = linear_plots(sc, model, lm, plot) if plot is not None else []
    zeros = tip_zeros(lm)
    if json_output:
        data = lm.to_json()
        data["tip_zeros"] = zeros.to_json() if zeros is not None else None  # None: clamped joints
        typer.echo(_json(data))
        return
    from .report import linear_table

    console = _console()
    console.print(linear_table(lm))
    if zeros is not None:
        console.print(zeros.text())
    for path in written:
        console.print(f"wrote {path}")


# =========================================================================== control


@app.command()
def control(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file with [controller].")],
    json_output: Annotated[bool, typer.Option("--json", help="Print the design and metrics as JSON.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for control.png.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")] = False,
    design_file: Annotated[
        Path | None,
        typer.Option("--design", metavar="DESIGN.json", help="Run this saved design (.json or .nc) instead of designing one (on "
                     "this scenario's arm; its [controller], or the design's, sets target and plant)."),
    ] = None,
    save_design: Annotated[
        Path | None, typer.Option("--save-design", metavar="DESIGN.json", help="Write the lqr/lqg design to this file "
                                  "(.json, or .nc: NetCDF with named states, inputs and measurements).")
    ] = None,
    t_end: Annotated[
        float | None, typer.Option("--t-end", help="End of the closed loop (s; default: [controller] t_end, else "
                                   "[simulation] t_end): long enough for a design checked on another scenario to "
                                   "settle.")
    ] = None,
) -> None:
    """Design the scenario's [controller] on its model and check it on the full nonlinear arm."""
    from .io import check_output_directory, check_output_path
    from .simulation.monitor import StopSignals

    with _user_errors(), StopSignals() as stop:  # (a signal between or after the runs is kept, as in simulate)
        if plot is not None:
            check_output_directory(plot, "--plot")
        if save_design is not None:
            if save_design.suffix.lower() not in (".json", ".nc"):
                raise ValueError(f"--save-design {str(save_design)!r}: the extension must be .json or .nc")
            check_output_path(save_design, "netcdf" if save_design.suffix.lower() == ".nc" else "json",
                              "--save-design")
        if design_file is not None and not design_file.exists():  # (before the scenario is read)
            raise ValueError(f"--design {str(design_file)!r}: no such file")
        if design_file is not None and design_file.is_dir():
            raise ValueError(f"--design {str(design_file)!r}: is a directory; expected a design file (.json or .nc)")
        sc = _scenario(scenario_file)
        if t_end is not None and not (math.isfinite(t_end) and t_end > sc.simulation.t_start):
            raise ValueError(f"--t-end {t_end!r} is not allowed; expected a time > t_start = "
                             f"{sc.simulation.t_start:g} (s)")
        if save_design is not None and design_file is None and sc.controller is not None \
                and sc.controller.type not in ("lqr", "lqg"):
            raise ValueError(f"--save-design: a {sc.controller.type} controller is not a saved design (lqr or lqg)")
        design = None
        if design_file is not None:
            from .control.design import Design

            design = Design.load(design_file)
        elif sc.controller is None:
            raise ValueError(f"{scenario_file}: no [controller] table (or give --design DESIGN.json)")
        _progress_logging(quiet)
        from .control.experiment import run_controller
        # the command reports metrics and plots angles, torques and deflections: no energy outputs
        # (a run stopped by Ctrl-C or SIGTERM is kept: its tables, design and figure, then exit 130 or 143)
        report = run_controller(sc, progress=False if quiet else True, design=design, energies=False, t_end=t_end,
                                on_signal="return")
        report.result.attrs["scenario"] = sc.name
        written = []
        if save_design is not None:
            if report.saved is None:
                raise ValueError("--save-design: a pd controller is not a saved design (lqr or lqg)")
            written.append(report.saved.save(save_design))
        if plot is not None:
            from .plots import plot_control

            plot.mkdir(parents=True, exist_ok=True)
            written.append(plot_control(report, plot / "control.png"))
    from .report import control_tables
    if json_output:
        typer.echo(_json(report.to_json(), default=lambda c: [c.real, c.imag] if isinstance(c, complex) else str(c)))
    else:
        console = _console()
        for table in control_tables(report):
            console.print(table)
        for path in written:
            console.print(f"wrote {path}")
    sig = report.interrupted or stop.stop_signal
    if sig:
        kind = report.settings.type
        if report.result.interrupted:
            line = f"the {kind}'s closed loop was {report.result.message}; what it computed is above"
        elif isinstance(report.info.get("pd_equal_bandwidth"), str):  # (the PD baseline was stopped or not run)
            line = f"{report.info['pd_equal_bandwidth']}; the {kind}'s closed loop above is complete"
        elif not report.result.success:
            line = f"the {kind}'s closed loop failed: {report.result.message}"
        else:
            line = f"the signal ({sig}) came after the runs had reached their end; they are complete above"
        typer.echo(f"stopped: {line}", err=True)
        raise typer.Exit(STOP_EXIT.get(sig, 130))
    if not report.result.success:
        typer.echo(f"closed-loop simulation failed: {report.result.message}", err=True)
        raise typer.Exit(1)


@app.command()
def plan(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file with [plan].")],
    json_output: Annotated[bool, typer.Option("--json", help="Print the plan's figures as JSON.")] = False,
    out: Annotated[Path | None, typer.Option("--out", metavar="PLAN.csv", help="Write the torque table (the "
                                             "[input] table format) to this file.")] = None,
    plot: Annotated[Path | None, typer.Option("--plot", metavar="PLAN.png", help="Figure of the torques, joints "
                                              "and tips, against the ZVD-shaped PD move when [plan] names its gains "
                                              "(default with --out: beside the table, PLAN.png).")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
) -> None:
    """Plan an optimal rest-to-rest move ([plan]) on the scenario's model, and check it on the full nonlinear arm.
    Exit status 1 when the plan is not a success (ipopt failed, or the plant misses the residual or the target):
    what was found is still written, marked."""
    from .io import check_output_path

    with _user_errors():
        if out is not None:
            check_output_path(out, "csv", "--out")
            plot = plot if plot is not None else out.with_suffix(".png")
        if plot is not None:
            check_output_path(plot, "png", "--plot")
        sc = _scenario(scenario_file)
        if sc.plan is None:
            raise ValueError(f"{scenario_file}: no [plan] table")
        _progress_logging(quiet)
        from .control.plan import plan_motion

        try:
            report = plan_motion(sc)
        except KeyboardInterrupt:
            typer.echo("stopped: interrupted before the plan was found; nothing written", err=True)
            raise typer.Exit(STOP_EXIT["SIGINT"]) from None
        except SystemExit as exc:
            if exc.code != STOP_EXIT["SIGTERM"]:
                raise
            typer.echo("stopped: terminated before the plan was found; nothing written", err=True)
            raise typer.Exit(STOP_EXIT["SIGTERM"]) from None
        report.result.attrs["scenario"] = sc.name
        written = []
        if out is not None:
            written.append(report.write_csv(out))
        if report.interrupted and report.result.interrupted:  # the solved plan is written; its check was stopped,
            for path in written:  # so no figure or table of it
                typer.echo(f"wrote {path}", err=True)
            typer.echo(f"stopped: {report.message}", err=True)
            raise typer.Exit(STOP_EXIT.get(report.interrupted, 130))
        if plot is not None:
            from .plots import plot_plan

            written.append(plot_plan(report, plot))
    report.info["plot"] = str(plot) if plot is not None else None
    report.info["table"] = str(out) if out is not None else None
    if json_output:
        typer.echo(_json(report.to_json()))
    else:
        from .report import plan_table

        console = _console()
        console.print(plan_table(report))
        for path in written:
            console.print(f"wrote {path}")
    if report.interrupted:  # checked on the plant; stopped after the check (its last stretch, or the PD comparison)
        typer.echo(f"stopped: {report.message}", err=True)
        raise typer.Exit(STOP_EXIT.get(report.interrupted, 130))
    if not report.success:
        typer.echo(f"plan not accepted: {report.message}", err=True)
        raise typer.Exit(1)


# =========================================================================== measurements


def _log_for(sc, log_file: Path, offset: float):
    """The log, its bridge voltages converted to strain by the scenario's sensors."""

    from .measurements import read_log, to_strain
    return to_strain(read_log(log_file), sc.sensors)


def _log_and_input(sc, log_file: Path, offset: float, input_from_log: str | None):
    """(scenario, log, torque columns): the log checked (its time in seconds) before any run; with
    ``--input-from-log`` the scenario driven by the log's torque columns, which leave the log's sensors."""
    from .measurements import check_time_span, check_time_step, scenario_with_log_input

    log = _log_for(sc, log_file, offset)
    check_time_step(log, sc.simulation.dt_output)
    check_time_span(log, sc.simulation.t_start, sc.simulation.t_end, offset)
    if input_from_log is None:
        return sc, log, []
    sc = scenario_with_log_input(sc, log, input_from_log, offset=offset)
    used = [c.strip() for c in input_from_log.split(",")]
    return sc, log.without(used), used


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are one file: the same resolved path (symlinks followed), or the same inode."""
    import os

    try:
        return Path(a).resolve() == Path(b).resolve() or (Path(a).exists() and Path(b).exists()
                                                          and os.path.samefile(a, b))
    except OSError:
        return False


_INPUT_FROM_LOG_HELP = ("Drive the model by the log's torque columns (N m, one per joint in joint order, e.g. "
                        "tau_1,tau_2) instead of the scenario's [input]: linearly interpolated, as [input] table.")


@app.command()
def compare(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    log_file: Annotated[Path, typer.Argument(metavar="LOG.csv", help="Log: CSV or NetCDF with 't' and sensor columns.")],
    offset: Annotated[float, typer.Option("--offset", help="Log time of the model's t = 0 (s).")] = 0.0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for compare.png.")] = None,
    signals: Annotated[
        str | None,
        typer.Option("--signals", help="Outputs to compare, comma-separated (default: the scenario's [[sensors]], "
                     "or every log column that is an output when it has none)."),
    ] = None,
    input_from_log: Annotated[
        str | None, typer.Option("--input-from-log", metavar="TAU_1,TAU_2", help=_INPUT_FROM_LOG_HELP)
    ] = None,
) -> None:
    """Compare a scenario's simulation with a measured log, sensor by sensor."""
    import numpy as np
    from rich.table import Table
    from rich.text import Text
    from .io import check_output_directory

    with _user_errors():
        if plot is not None:
            check_output_directory(plot, "--plot")
        if not math.isfinite(offset):
            raise ValueError(f"--offset {offset} is not allowed; expected a finite time (s)")
        sc = _scenario(scenario_file)
        sc, log, used = _log_and_input(sc, log_file, offset, input_from_log)
        from .measurements import column_warnings, compare as cmp_fn
        from .measurements.compare import unquantized

        # the signals are checked against the model's outputs before the run
        model = sc.model()
        outputs = list(sc.output_map(model).names)
        sensor_labels = [c for s in sc.sensors for c in s.columns]
        if signals is not None:
            chosen = [n.strip() for n in signals.split(",") if n.strip()]
            if not chosen:
                raise ValueError(f"--signals {signals!r}: name at least one signal, e.g. "
                                 f"{(sensor_labels or outputs)[0]}")
            inputs = [n for n in chosen if n in used]
            if inputs:
                raise ValueError(f"--signals {signals!r}: {', '.join(inputs)} drives the model (--input-from-log) "
                                 "and is not compared")
            unknown = [n for n in chosen if n not in outputs]
            if unknown:
                others = [n for n in outputs if n not in sensor_labels]
                raise ValueError(f"--signals {signals!r} is not allowed: {', '.join(unknown)} is not an output of the "
                                 f"model; its sensors are {', '.join(sensor_labels) or 'none'}, and its other outputs "
                                 f"{', '.join(others)}")
            missing = [n for n in chosen if n not in log.names]
            if missing:
                raise ValueError(f"--signals {signals!r}: the log {log_file} has no column {', '.join(missing)}")
        result = sc.run(model=model)
        if signals is None:  # the scenario's sensors that the log holds; without sensors, every column that is an output
            chosen = [n for n in result.sensor_labels if n in log.names] or None
        cmp = cmp_fn(result, log, sensors=chosen, offset=offset, model_signals=unquantized(sc.sensors))
        expected = [c for s in sc.sensors for c in s.columns] if signals is None else []
        cmp.info["warnings"] = column_warnings(log, expected, list(result.outputs), used_as_input=used)
        written = []
        if plot is not None:
            from .plots import plot_log_comparison

            plot.mkdir(parents=True, exist_ok=True)
            written.append(plot_log_comparison(cmp, plot / "compare.png", title=f"{sc.name} against {log_file.name}"))
    if json_output:
        typer.echo(_json(cmp.to_json()))
        return
    console = _console()
    t = Table(title=f"{sc.name} against {log_file}", title_justify="left")
    for h in ("sensor", "unit", "samples", "RMS", "max", "NRMS", "fit %", "f log (Hz)", "f model (Hz)", "ζ log",
              "ζ model"):
        t.add_column(h, justify="right")
    for name, m in cmp.metrics.items():
        t.add_row(name, cmp.units.get(name, "") or "-", str(m["samples"]), f"{m['rms']:.4g}", f"{m['max']:.4g}",
                  f"{m['nrms']:.4g}",
                  f"{m['fit_percent']:.3f}", f"{m['frequency_hz']:.4g}", f"{m['model_frequency_hz']:.4g}",
                  f"{m['damping_ratio']:.3g}", f"{m['model_damping_ratio']:.3g}")
    console.print(t)
    dropped = {k: v for k, v in cmp.dropped.items() if v}
    if dropped:
        console.print("missing samples dropped: " + ", ".join(f"{k} {v}" for k, v in dropped.items()))
    for w in cmp.info["warnings"]:
        console.print(Text("warning: ", style="yellow") + Text(w))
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
    force: Annotated[
        bool, typer.Option("--force", help="Let --out overwrite the scenario file or the log.")
    ] = False,
    input_from_log: Annotated[
        str | None, typer.Option("--input-from-log", metavar="TAU_1,TAU_2", help=_INPUT_FROM_LOG_HELP)
    ] = None,
    encoders: Annotated[
        str, typer.Option("--encoders", help="How quantized encoders are fitted: samples (each sample against the "
                          "unquantized angle, the default) or crossings (at the instants their counts change: far "
                          "more precise on a moving arm; see docs/measurements.md for when its intervals hold).")
    ] = "samples",
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
) -> None:
    """Fit a scenario's parameters to a log: values, standard errors, 95 % intervals, correlations, goodness of fit.

    Ctrl-C stops the fit: the best point so far is printed (and written with --out), marked interrupted, and the
    exit status is 130."""
    import numpy as np
    from rich.table import Table
    from rich.text import Text
    from .io import atomic_path
    from .io import check_output_directory, check_output_path

    with _user_errors():
        from .schema import ENCODER_FITS

        if encoders not in ENCODER_FITS:
            raise ValueError(f"--encoders {encoders!r} is not allowed; expected one of {', '.join(ENCODER_FITS)}")
        if any(not p.strip() for p in fit.split(",")):
            raise ValueError(f"--fit {fit!r} is not allowed: an empty name; expected comma-separated "
                             "link<i>.<field> or arm.gravity")
        if plot is not None:
            check_output_directory(plot, "--plot")
        if out is not None:
            check_output_path(out, "toml", "--out")  # .toml, in an existing writable directory
            for what, path in (("the scenario file", scenario_file), ("the log", log_file)):
                if not force and _same_file(out, path):
                    raise ValueError(f"--out {str(out)!r} would overwrite {what} {str(path)!r}; give another path "
                                     "(or --force)")
        sc = _scenario(scenario_file)
        sc, log, used = _log_and_input(sc, log_file, offset, input_from_log)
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
        omap = sc.output_map(sc.model())
        outputs = omap.names
        from .measurements.identify import fit_columns

        fitted_to = fit_columns(log, outputs)  # the columns the fit uses
        for name in sig:
            if name not in fitted_to:
                raise ValueError(f"--noise {noise!r}: {name!r} is not a sensor the fit uses; expected one of "
                                 f"{', '.join(fitted_to) or 'none'} (the log's sensors and outputs of the model)")
        from .measurements import column_warnings, compare as cmp_fn, identify as fit_fn, write_fitted
        from .measurements.compare import unquantized
        _progress_logging(quiet)
        with warnings.catch_warnings(record=True) as caught:  # (a run's warnings, once each, as warning lines)
            warnings.simplefilter("always")
            res = fit_fn(sc, log, [p.strip() for p in fit.split(",")], offset=offset, noise=sig or None,
                         progress=not quiet, encoders=encoders)
        for w in dict.fromkeys(str(c.message) for c in caught):
            res.warnings.append(f"a run of the fit: {w}")
        res.warnings[:0] = column_warnings(log, [c for s in sc.sensors for c in s.columns], outputs, used)
        written = []
        if out is not None and not (res.success or res.interrupted):
            res.warnings.append(f"{out} not written: the fit did not converge, so its values are no estimate")
        elif out is not None:
            text = write_fitted(Path(scenario_file).read_text(), res.parameters, res.values,
                                None if res.interrupted else res.ci95,
                                note=f"# fit interrupted: the best point after {res.evaluations} simulations, no "
                                     "interval" if res.interrupted else None)
            with atomic_path(out) as tmp:
                tmp.write_text(text)
            written.append(Path(out))
        if plot is not None:
            from .plots import plot_log_comparison

            plot.mkdir(parents=True, exist_ok=True)
            angles = unquantized(sc.sensors)
            before = cmp_fn(sc.run(), log, sensors=fitted_to, offset=offset, modes=False, model_signals=angles)
            after = cmp_fn(res.fitted.run(), log, sensors=fitted_to, offset=offset, modes=False, model_signals=angles)
            written.append(plot_log_comparison(before, plot / "identify.png", fitted=after,
                                               title=f"{sc.name}: the scenario and the fit against {log_file.name}"))
    if json_output:
        typer.echo(_json(res.to_json()))
    else:
        console = _console()
        t = Table(title=f"fit of {sc.name} to {log_file} ({res.evaluations} simulations, {res.wall_time:.1f} s)",
                  title_justify="left")
        from .schema import parameter_unit

        for h in ("parameter", "unit", "start", "fitted", "std. error", "95 % interval"):
            t.add_column(h, justify="right")
        for p, v, se, (a, b), start in zip(res.parameters, res.values, res.stderr, res.ci95, res.start):
            t.add_row(p.name, parameter_unit(p.name), f"{start:.6g}", f"{v:.6g}", f"{se:.3g}", f"[{a:.6g}, {b:.6g}]")
        console.print(t)
        units = omap.units
        gof = res.goodness_of_fit.get("sensors", {})
        r = Table(title="residuals per sensor", title_justify="left")
        for h in ("sensor", "unit", "noise σ", "RMS before", "RMS after", "max after", "χ²/dof", "Ljung–Box p"):
            r.add_column(h, justify="right")
        for name in res.residual_rms_after:
            g = gof.get(name, {})
            p_lb = g.get("ljung_box_p")
            r.add_row(name, units.get(name, ""), f"{res.noise[name]:.3g}", f"{res.residual_rms_before[name]:.4g}",
                      f"{res.residual_rms_after[name]:.4g}", f"{res.residual_max_after.get(name, float('nan')):.4g}",
                      f"{g['chi2_per_dof']:.3g}" if "chi2_per_dof" in g else "-",
                      f"{p_lb:.2g}" if p_lb is not None else ("quantized" if g.get("noise") == "quantized" else
                                                              f"{g['crossings']} crossings" if "crossings" in g else "-"))
        if any("crossings" in g for g in gof.values()):
            r.caption = ("an encoder fitted at its crossings, the instants its count changes: its χ²/dof is theirs, "
                         "their number in the last column (noise σ and RMS: at its samples, h/√12)")
        console.print(r)
        for w in res.warnings:
            console.print(Text("warning: ", style="yellow") + Text(w))
        state = "interrupted" if res.interrupted else "converged" if res.success else "not converged"
        console.print(f"{state}: {res.message}")
        for path in written:
            console.print(f"wrote {path}")
    if res.interrupted:
        typer.echo(f"stopped: {res.message}", err=True)
        raise typer.Exit(STOP_EXIT["SIGINT"])
    if not res.success:
        raise typer.Exit(1)


# =========================================================================== sweep


@app.command()
def sweep(
    scenario_file: Annotated[Path, typer.Argument(metavar="SCENARIO.toml", help="Scenario TOML file.")],
    vary: Annotated[list[str], typer.Option("--vary", help="name=start:stop:count or name=v1,v2,... (repeat).")],
    out: Annotated[Path, typer.Option("--out", help="The results' Zarr store (e.g. run.zarr).")],
    sample: Annotated[str | None, typer.Option("--sample", help="lhs:N, a Latin hypercube over the --vary ranges.")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of --sample (default 0).")] = None,
    metrics: Annotated[str, typer.Option("--metrics", help="Comma-separated: " + ", ".join(
        ("peak_tip", "final_tip", "rms_tip", "settling_time", "final_theta", "f1", "modes"))
        + "; with an lqr or lqg [controller] also stable, overshoot, vibration_settling.")] = "peak_tip,f1",
    workers: Annotated[int | None, typer.Option("--workers", help="Workers of the local cluster (default: the cores).")] = None,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Address of a running Dask scheduler.")] = None,
    batch: Annotated[int, typer.Option("--batch", help="Cases per task.")] = 64,
    case_time_limit: Annotated[float | None, typer.Option(
        "--case-time-limit", help="Seconds of wall time for each case's run; a case past them is recorded as "
                                  "failed (default: no limit).")] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="Directory for a figure per metric.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")] = False,
) -> None:
    """Run a scenario over a grid or sample of parameters on Dask; resumable (run the same command again)."""
    from rich.text import Text
    from .io import check_output_directory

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
        if workers is not None and scheduler is not None:
            raise ValueError("--workers sets the workers of the sweep's own local cluster; a --scheduler's cluster "
                             "has its own: give one of them")
        ms = tuple(m.strip() for m in metrics.split(",") if m.strip())
        from .sweep.run import (METRICS, SweepSpec, case_values, check_spec, metric_names, open as open_sweep,
                                parse_vary, run_sweep)
        bad = [m for m in ms if m not in METRICS]
        if bad or not ms:
            raise ValueError(f"--metrics {metrics!r} is not allowed; expected some of {', '.join(METRICS)}")
        sc = _scenario(scenario_file)
        if seed is not None and sample is None:
            raise ValueError(f"--seed {seed}: it seeds --sample, which is not given (a grid has no seed)")
        seed = 0 if seed is None else seed
        if sample is not None:  # a Latin hypercube samples ranges: a list of values would be read as its span
            lists = [v for v in vary if ":" not in v.partition("=")[2]]
            if lists:
                raise ValueError(f"--vary {lists[0]!r}: --sample lhs:N samples each parameter's range, given as "
                                 "name=start:stop:count; a list of values is a grid's")
        parsed = [parse_vary(v) for v in vary]
        names = tuple(n for n, _ in parsed)
        axes = [a for _, a in parsed]
        values, sampling = case_values(axes, sample, seed)
        spec = SweepSpec(names=names, values=values, metrics=ms, grid=None if sample else tuple(axes),
                         sampling=sampling, batch=batch, case_time_limit=case_time_limit)
        check_spec(sc, spec, option="--vary", metrics_option="--metrics",  # before a worker starts
                   limit_option="--case-time-limit")
        _progress_logging(quiet)
        start = time.perf_counter()
        from .simulation.monitor import StopSignals
        from .sweep.run import SweepInterrupted

        # Ctrl-C and SIGTERM stop the sweep alike, the finished batches kept; both handlers are set here, as a
        # simulation's monitor sets them: a process started with Ctrl-C ignored (a shell's background job) would
        # otherwise never see it
        with StopSignals() as stop:
            try:
                summary = run_sweep(scenario_file, spec, out, workers=workers, scheduler=scheduler,
                                    progress=not quiet, stop=stop)
            except SweepInterrupted as exc:
                typer.echo(f"stopped: {exc}", err=True)
                raise typer.Exit(STOP_EXIT.get(stop.stop_signal, 130)) from None
        wall = time.perf_counter() - start
        ds = open_sweep(out)
        written = []
        if plot is not None:
            from .plots import plot_sweep

            plot.mkdir(parents=True, exist_ok=True)
            for m in metric_names(sc, ms):
                written.append(plot_sweep(ds, m, plot / f"sweep_{m}.png"))
    console = _console()
    if summary["resumed"] and summary["computed"] == 0:
        console.print(f"{summary['cases']} cases: already complete in {out} (nothing computed); "
                      f"{summary['failed']} failed")
    else:
        console.print(f"{summary['cases']} cases ({summary['computed']} computed now"
                      + (", resumed" if summary["resumed"] else "") + f") in {wall:.1f} s; "
                      f"{summary['failed']} failed; wrote {out}")
    failures = json.loads(ds.attrs.get("failures", "{}"))
    for k, msg in list(failures.items())[:5]:
        console.print(Text(f"case {k}: ", style="yellow") + Text(msg), soft_wrap=True)  # one line per case
    for path in written:
        console.print(f"wrote {path}")


# =========================================================================== validate


def _float_list(text: str, name: str) -> list[float]:
    import numpy as np
    try:
        vals = [float(p) for p in str(text).split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--{name} {text!r} is not allowed; expected comma-separated numbers > 0") from None
    if not vals or any(not (math.isfinite(v) and v > 0) for v in vals):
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
    with _user_errors():
        from .io import check_output_directory

        check_output_directory(out, "--out", parents=True)  # (the default out/validate: its writer makes the levels)
    import numpy as np
    from .io import atomic_path

    console = _console()
    with _user_errors():
        try:
            import exudyn  # noqa: F401
        except ImportError:
            raise ValueError("flexarm validate needs the 'exudyn' package (pip install 'exudyn>=1.9,<2')") from None
        sc = _scenario(scenario_file)
        if sc.is_inverse:
            raise ValueError(f"{scenario_file}: validate needs forward dynamics ([input] torques)")
        if not sc.arm.flexible_indices:
            raise ValueError(f"{scenario_file}: the arm has no flexible link")
        if t_end is not None and not (math.isfinite(t_end) and t_end > sc.simulation.t_start):
            raise ValueError(f"--t-end {t_end} is not allowed; expected > t_start = {sc.simulation.t_start}")
        if elements < 1:
            raise ValueError(f"--elements {elements} is not allowed; expected an integer >= 1")
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"--step {step} is not allowed; expected a number of seconds > 0")
        if dt_output is None:
            dt_output = sc.simulation.dt_output or 0.01
        if not (math.isfinite(dt_output) and dt_output >= step):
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
        from .validation.exudyn_peer import (
            compare_scenario,
            convergence_markdown,
            convergence_study,
            peer_from_scenario,
            plot_comparison,
            richardson as extrapolate,
            write_comparison_csv,
        )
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
