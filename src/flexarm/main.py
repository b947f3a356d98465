"""The ``make run`` job: modal tables, the payload study, the seed-000 experiment and TGM vs AIM.

``python -m flexarm.main [OUT_DIR]`` writes under ``out/`` (default):

* ``modes.md`` — modal tables of the two seed arms (also printed), with the mode-shape plots
  ``modes_seed000_link2.png``, ``modes_seed002_link1.png``, ``modes_seed002_link2.png``;
* ``payload_seed002.md`` / ``.png`` — natural frequencies of the seed-002 arm vs payload 0 … 0.5 kg;
* ``seed000_pulse.nc`` / ``.csv`` and the plots in ``seed000_pulse/`` — the seed-000 experiment
  (0.412 N m on both joints for 5 s, then released; 10 s), with a summary table (peak and final tip
  deflection, dominant frequency of the tip deflection, max |w|/L, nfev, wall time);
* ``reduction_seed000_pulse.md`` / ``.csv`` / ``_tip.png`` / ``_error_cost.png`` — the
  TGM-vs-AIM reduction study at N = 5 and 10 over the first ``STUDY_T_END`` seconds.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike
from rich.console import Console
from rich.table import Table
from rich.text import Text

from .report import link_statistics, mode_plot_title, modes_markdown, modes_tables, simulation_tables
from .description import Arm
from .io import atomic_path, sidecar_path, write_csv, write_netcdf
from .modes.loads import link_modes
from .plots import plot_mode_shapes, plot_payload_study, plot_simulation
from .scenario import Scenario
from .studies.payload import payload_study

__all__ = ["examples_dir", "dominant_frequency", "run", "main"]

ARMS = {"seed000": "seed000_rigid_flexible.toml", "seed002": "seed002_two_flexible.toml"}
SCENARIO = "seed000_pulse.toml"
PAYLOADS = np.linspace(0.0, 0.5, 6)
#: Time span (s) and reference size of the reduction study in the main job. The full 20 s study with a
#: 20-mode reference takes hours on two cores (the reference must resolve ω20 ≈ 3e5 rad/s); the
#: ``flexarm reduce`` command runs it at any length.
STUDY_T_END = 0.5
STUDY_REFERENCE_MODES = 12


def examples_dir() -> Path:
    """The repository's ``examples/`` (beside ``src/``), else ``./examples``."""
    here = Path(__file__).resolve().parents[2] / "examples"
    if (here / SCENARIO).is_file():
        return here
    return Path.cwd() / "examples"


def dominant_frequency(t: ArrayLike, y: ArrayLike, oversample: int = 8, f_min: float = 0.0) -> float:
    """Frequency (Hz) of the largest FFT peak above ``f_min`` of the linearly detrended, Hann-windowed signal.

    The spectrum is zero-padded ``oversample`` times and the peak refined by a parabola through
    the three largest bins (log amplitude). Returns ``nan`` for fewer than 8 samples or a flat signal.
    """
    from scipy.signal import detrend

    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size < 8 or not np.all(np.isfinite(y)):
        return float("nan")
    dt = float(np.mean(np.diff(t)))
    z = detrend(y, type="linear") * np.hanning(y.size)
    if not np.any(z):
        return float("nan")
    n = int(2 ** np.ceil(np.log2(y.size * oversample)))
    amp = np.abs(np.fft.rfft(z, n))
    freq = np.fft.rfftfreq(n, dt)
    lo = max(1, int(np.ceil(oversample)), int(np.ceil(f_min / freq[1])))  # skip the DC lobe (and below f_min)
    if lo >= amp.size - 1:
        return float("nan")
    k = lo + int(np.argmax(amp[lo:]))
    if 0 < k < amp.size - 1:
        a, b, c = np.log(amp[k - 1 : k + 2] + 1e-300)
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        return float(freq[k] + shift * (freq[1] - freq[0]))
    return float(freq[k])


def _write_text(path: Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def run(out_dir: str | Path = "out", console: Console | None = None) -> tuple[list[Path], bool]:
    """Run the whole job, writing under ``out_dir``; returns the files written and the run's success."""
    console = console or Console(highlight=False, markup=False)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ex = examples_dir()
    written: list[Path] = []
    start = time.perf_counter()

    # (a) modal tables of the seed arms ------------------------------------------------------
    console.rule("natural frequencies of the seed arms")
    md = ["# Natural frequencies and mode shapes of the seed arms\n",
          "Joint angles 0 (the tip loads of configuration-dependent links are evaluated there).\n"]
    arms: dict[str, Arm] = {}
    for key, name in ARMS.items():
        arm = Arm.from_toml(ex / name)
        arms[key] = arm
        found = link_modes(arm)
        console.print(f"{key} ({name})", style="bold")
        for table in modes_tables(arm, found):
            console.print(table)
        md.append(modes_markdown(arm, found, title=f"{key} ({name})"))
        for i, bm in found.items():
            written.append(plot_mode_shapes(bm, out / f"modes_{key}_link{i + 1}.png",
                                            title=mode_plot_title(arm, i, bm, key)))
    written.insert(0, _write_text(out / "modes.md", "\n".join(md)))

    # (b) payload study of seed 002 ------------------------------------------------------------
    console.rule("natural frequencies vs payload (seed002)")
    study = payload_study(arms["seed002"], PAYLOADS, name="seed002")
    text = study.to_markdown()
    console.print(text, soft_wrap=True)
    written.append(_write_text(out / "payload_seed002.md", text))
    written.append(plot_payload_study(study, out / "payload_seed002.png"))

    # (c) the seed 000 constant-torque run ----------------------------------------------------
    console.rule("seed000: the experiment — 0.412 N m on both joints for 5 s, then released, 10 s")
    sc = Scenario.from_toml(ex / SCENARIO)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # result.warnings are printed below
        result = sc.run(progress=sys.stdout.isatty())
    stem = Path(SCENARIO).stem
    written.append(write_netcdf(result, out / f"{stem}.nc", scenario=sc.name,
                                scenario_toml=(ex / SCENARIO).read_text()))
    written.append(write_csv(result, out / f"{stem}.csv", scenario=sc.name))
    written.append(sidecar_path(out / f"{stem}.csv"))
    if result.t.size >= 2:
        written += plot_simulation(result, out / stem)
    for table in simulation_tables(result):
        console.print(table)
    for note in result.warnings:
        console.print(Text("warning: ", style="yellow") + Text(note))
    stats = link_statistics(result)
    f_modes = link_modes(sc.arm)
    summary = Table(title=f"{stem}: summary", title_justify="left")
    summary.add_column("quantity")
    for j in stats:
        summary.add_column(f"link {j}", justify="right")
    rows: dict[str, list[str]] = {
        "peak |w_tip| (mm)": [], f"w_tip at t = {result.t[-1]:g} s (mm)": [],
        # (above 1 Hz: below it the tip's spectrum is the slow, quasi-static bending of the arm's swing)
        "dominant frequency of w_tip above 1 Hz (Hz)": [], "f1 of the assumed (clamped) modes (Hz)": [],
        "max |w|/L at the output rows": [],
    }
    for j, s in stats.items():
        vals = [f"{1e3 * s['peak']:.4g}", f"{1e3 * s['final']:.4g}",
                f"{dominant_frequency(result.t, result.tip_deflection(j), f_min=1.0):.4g}",
                f"{f_modes[j - 1].frequency_hz[0]:.4g}", f"{s['ratio']:.3g}"]
        for key, v in zip(rows, vals):
            rows[key].append(v)
    for key, vals in rows.items():
        summary.add_row(key, *vals)
    summary.add_row("nfev", *[str(result.nfev)] * len(stats))
    summary.add_row("wall time (s)", *[f"{result.wall_time:.3g}"] * len(stats))
    console.print(summary)
    if not result.success:
        console.print(Text("the simulation failed: ", style="red") + Text(result.message))

    # (d) the seed's TGM-vs-AIM reduction study at N = 5 and 10 (first STUDY_T_END s of the run)
    from .report import write_study
    from .studies.reduction import reduction_study

    console.rule(f"reduction study: TGM vs AIM, N = 5 and 10, first {STUDY_T_END:g} s")
    study = reduction_study(
        sc, modes=(5, 10), keep=(1, 2, 3), methods=("auto",), reference_modes=STUDY_REFERENCE_MODES,
        # the cases at rtol 1e-9 (as `flexarm reduce`), the reference at 1e-11: the integration's error below the
        # models' own (at the library's 1e-6 TGM(10) had looked 66× worse than TGM(3))
        reference_rtol=1e-11, rtol=1e-9, atol=1e-12, repeats=1, t_end=STUDY_T_END,
        log=lambda m: console.print(f"  {m}", style="dim"),
    )
    console.print(study.to_markdown(), soft_wrap=True)
    written += write_study(study, out)

    console.rule("files")
    console.print(f"written under {out.resolve()}/ in {time.perf_counter() - start:.1f} s:")
    for path in written:
        console.print(f"  {path}")
    return written, bool(result.success)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m flexarm.main [OUT_DIR]``; returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 1 or (args and args[0] in ("-h", "--help")):
        print("usage: python -m flexarm.main [OUT_DIR]   (default: out)")
        return 0 if args and args[0] in ("-h", "--help") else 2
    _, ok = run(args[0] if args else "out")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
