"""Figures of mode shapes, payload studies and simulation results (matplotlib, no GUI needed).

Every figure is built on a :class:`matplotlib.figure.Figure` with an Agg canvas (no pyplot state,
no display) and written atomically with :func:`flexarm.io.atomic_path`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from .io import atomic_path
from .outputs.kinematics import arm_points

if TYPE_CHECKING:  # pragma: no cover
    from .equations.model import Model
    from .modes.beam import BeamModes
    from .simulation.simulate import SimulationResult
    from .studies.payload import PayloadStudy

__all__ = [
    "new_figure",
    "save_figure",
    "plot_mode_shapes",
    "plot_payload_study",
    "plot_joints",
    "plot_tip_deflection",
    "plot_torques",
    "plot_snapshots",
    "plot_simulation",
    "arm_points",
    "auto_magnify",
    "envelope",
    "signals_figure",
    "motion_instants",
    "arm_frames",
    "ArmAnimation",
    "MAX_FRAMES",
]


def new_figure(width: float = 7.0, height: float = 4.5) -> Figure:
    """A figure with an Agg canvas attached (usable without pyplot)."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically and return the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


# --------------------------------------------------------------------------- modes


def plot_mode_shapes(modes: "BeamModes", path: str | os.PathLike, title: str | None = None, n: int = 201) -> Path:
    """Mode shapes φn(x), each normalized to max |φn| = 1, with f (Hz) in the legend."""
    x = np.linspace(0.0, modes.length, n)
    phi = modes.shape(x)
    fig = new_figure()
    ax = fig.add_subplot()
    for k, (row, f) in enumerate(zip(phi, modes.frequency_hz)):
        scale = np.max(np.abs(row))
        ax.plot(x, row / scale if scale > 0 else row, label=f"mode {k + 1}: f = {f:.4g} Hz")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("φ(x) / max|φ|")
    tip = modes.tip
    ax.set_title(
        title or f"mode shapes (tip load M = {tip.mass:.4g} kg, S = {tip.first_moment:.4g} kg m, "
        f"J = {tip.inertia:.4g} kg m²)",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_payload_study(study: "PayloadStudy", path: str | os.PathLike) -> Path:
    """Natural frequency vs payload: one panel per flexible link, a band between min and max.

    The frequency axis is logarithmic so that all modes of a link fit in its panel.
    """
    links = study.links
    fig = new_figure(4.2 * len(links) + 1.0, 4.5)
    axes = fig.subplots(1, len(links), squeeze=False)[0]
    m = study.payloads
    for ax, j in zip(axes, links):
        lo, hi = study.f_min[j], study.f_max[j]
        for k in range(lo.shape[1]):
            (line,) = ax.plot(m, 0.5 * (lo[:, k] + hi[:, k]) if study.dependent[j] else lo[:, k],
                              marker="o", ms=3, label=f"mode {k + 1}")
            if study.dependent[j]:
                ax.fill_between(m, lo[:, k], hi[:, k], color=line.get_color(), alpha=0.25)
                ax.plot(m, lo[:, k], color=line.get_color(), lw=0.8)
                ax.plot(m, hi[:, k], color=line.get_color(), lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("payload (kg)")
        ax.set_ylabel("natural frequency (Hz)")
        note = "band: min–max over outer joint angles" if study.dependent[j] else "configuration independent"
        ax.set_title(f"link {j} ({study.mode_shapes[j]})\n{note}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    if study.name:
        fig.suptitle(f"natural frequencies vs payload: {study.name}", fontsize=10)
    return save_figure(fig, path)


# --------------------------------------------------------------------------- geometry


def auto_magnify(result: "SimulationResult", fraction: float = 0.08) -> float:
    """A round magnification that draws the peak deflection as ``fraction`` of the arm's reach (>= 1)."""
    reach = sum(link.length for link in result.physical.arm.links)
    peak = max(result.peak_deflection.values(), default=0.0)  # |w(x)| over the links and the run
    if peak <= 0 or not np.isfinite(peak):
        return 1.0
    raw = fraction * reach / peak
    if raw <= 1.0:
        return 1.0
    exp = 10.0 ** math.floor(math.log10(raw))
    mant = raw / exp
    return float((5 if mant >= 5 else 2 if mant >= 2 else 1) * exp)


# --------------------------------------------------------------------------- time histories


def _time_plot(t: NDArray, series: Sequence[tuple[str, NDArray]], ylabel: str, title: str, path) -> Path:
    fig = new_figure()
    ax = fig.add_subplot()
    for label, y in series:
        ax.plot(t, y, label=label, lw=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if series:
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def signals_figure(result: "SimulationResult", signals: Sequence[str]) -> Figure:
    """A figure of ``signals`` of a result against time: one panel per unit (signals of one unit share it),
    each axis labelled with its unit. Returned, not written (``SimulationResult.plot``)."""
    units = result.units
    missing = [s for s in signals if s not in result.outputs]
    if missing:
        raise ValueError(f"signals: {missing[0]!r} is not an output of this result; available: "
                         f"{', '.join(result.outputs)}")
    groups: dict[str, list[str]] = {}
    for s in signals:
        groups.setdefault(units.get(s, ""), []).append(s)
    fig = new_figure(7.0, 1.0 + 2.0 * len(groups))
    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (unit, names) in zip(axes, groups.items()):
        for n in names:
            ax.plot(result.t, result.outputs[n], lw=1.0, label=n)
        ax.set_ylabel(unit or "—")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(f"{_name(result)}: {result.model.describe()}", fontsize=10)
    return fig


def _name(result: "SimulationResult") -> str:
    return str(result.attrs.get("scenario", "simulation"))


def plot_joints(result: "SimulationResult", path: str | os.PathLike) -> Path:
    """Joint angles θ_i(t) (rad); under PD control the setpoints θ_ref,i(t) dashed in the same colour."""
    th = result.theta
    fig = new_figure()
    ax = fig.add_subplot()
    for i in range(th.shape[0]):
        (line,) = ax.plot(result.t, th[i], lw=1.0, label=f"θ{i + 1}")
        ref = result.outputs.get(f"theta_ref_{i + 1}")
        if ref is not None:
            ax.plot(result.t, ref, lw=1.0, ls="--", color=line.get_color(), label=f"θ{i + 1} setpoint")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("joint angle (rad)")
    ax.set_title(f"{_name(result)}: joint angles", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


#: oscillation cycles above which a time history is drawn as its envelope (min–max band per bin).
ENVELOPE_CYCLES = 40
#: bins of an envelope.
ENVELOPE_BINS = 400


def envelope(t: NDArray, y: NDArray, bins: int = ENVELOPE_BINS) -> tuple[NDArray, NDArray, NDArray]:
    """(t_mid, min, max) of ``y`` over ``bins`` equal runs of samples: the band a dense oscillation fills."""
    edges = np.unique(np.linspace(0, t.size, min(bins, t.size) + 1).astype(int))
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    mid = 0.5 * (t[edges[:-1]] + t[np.maximum(edges[1:] - 1, edges[:-1])])
    return mid, lo, hi


def _cycles(y: NDArray) -> float:
    """Oscillation cycles in ``y``: half the number of crossings of its mean."""
    if y.size < 3:
        return 0.0
    s = np.sign(y - np.mean(y))
    return 0.5 * float(np.count_nonzero(s[1:] * s[:-1] < 0))


def plot_tip_deflection(result: "SimulationResult", path: str | os.PathLike,
                        limit: float | None = None) -> Path:
    """Tip deflection w_j(L, t) (mm) of every flexible link, in its base frame.

    A long run of many cycles is drawn as its envelope (the min–max band over 400 bins) so that
    it stays readable; the small-deflection limit ±limit·L (default
    :data:`~flexarm.schema.SMALL_DEFLECTION_LIMIT`) is drawn when a link crosses it, for the second-order beam
    only (the exact beam has no such limit).
    """
    from .schema import SMALL_DEFLECTION_LIMIT

    limit = SMALL_DEFLECTION_LIMIT if limit is None else float(limit)
    fig = new_figure()
    ax = fig.add_subplot()
    banded = False
    for j in result.flexible_links:
        w = 1e3 * result.tip_deflection(j)
        L = result.physical.links[j - 1].link.length
        cycles = _cycles(w)
        if cycles > ENVELOPE_CYCLES:
            bins = max(20, min(ENVELOPE_BINS, int(cycles / 1.5)))  # a bin spans at least 1.5 cycles
            tm, lo, hi = envelope(result.t, w, bins)
            band = ax.fill_between(tm, lo, hi, alpha=0.45, lw=0.0, label=f"link {j} (envelope)")
            color = band.get_facecolor()[0]
            ax.plot(tm, lo, color=color, lw=0.6)
            ax.plot(tm, hi, color=color, lw=0.6)
            banded = True
        else:
            (line,) = ax.plot(result.t, w, lw=1.0, label=f"link {j}")
            color = line.get_color()
        exact = result.physical.arm.beam_kinematics == "exact"
        over = np.flatnonzero(np.abs(w) > 1e3 * limit * L) if not exact else np.zeros(0, dtype=int)
        if over.size:
            for sign in (1, -1):
                ax.axhline(sign * 1e3 * limit * L, color=color, ls=":", lw=1.2,
                           label=f"link {j}: small-deflection limit |w|/L = {limit:g}" if sign > 0 else None)
            t_cross = float(result.t[over[0]])
            ax.axvline(t_cross, color="tab:red", ls="--", lw=0.9,
                       label=f"link {j} beyond the limit from t = {t_cross:.3g} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tip deflection (mm)")
    title = f"{_name(result)}: tip deflection"
    if banded:
        title += " (min–max envelope)"
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if result.flexible_links:
        ax.legend(fontsize=8)
    return save_figure(fig, path)


#: line styles of joints 1, 2, 3, … in the torque figure, so that equal torques stay visible.
_JOINT_STYLES = ("-", "--", ":", "-.")


def plot_torques(result: "SimulationResult", path: str | os.PathLike) -> Path:
    """Joint torques τ_i(t) (N m): a line style per joint (equal torques stay visible); an unforced run says
    "no input" instead of drawing zeros."""
    tau = result.tau
    fig = new_figure()
    ax = fig.add_subplot()
    if not np.any(tau):
        ax.text(0.5, 0.5, "no input: every joint torque is zero", transform=ax.transAxes, ha="center", va="center")
    else:
        for i in range(tau.shape[0]):
            ax.plot(result.t, tau[i], ls=_JOINT_STYLES[i % len(_JOINT_STYLES)], lw=1.4 if i == 0 else 1.0,
                    label=f"τ{i + 1}")
        ax.legend(fontsize=8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("torque (N m)")
    ax.set_title(f"{_name(result)}: joint torques", fontsize=10)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def snapshot_indices(nt: int, count: int) -> NDArray[np.intp]:
    """``count`` (at most ``nt``) evenly spread output indices, first and last included."""
    if nt <= 0:
        return np.zeros(0, dtype=np.intp)
    return np.unique(np.round(np.linspace(0, nt - 1, min(count, nt))).astype(np.intp))


def _extent(frames: list[list[tuple[NDArray, NDArray]]]) -> tuple[float, float, float, float]:
    xs = np.concatenate([np.concatenate([p[0] for p in f] + [[0.0]]) for f in frames])
    ys = np.concatenate([np.concatenate([p[1] for p in f] + [[0.0]]) for f in frames])
    span = max(np.ptp(xs), np.ptp(ys), 1e-9)
    pad = 0.08 * span
    return xs.min() - pad, xs.max() + pad, ys.min() - pad, ys.max() + pad


def draw_arm(ax, points: list[tuple[NDArray, NDArray]], model: "Model", **style) -> list:
    """Draw one configuration (from :func:`arm_points`): rigid links grey, flexible links blue, joints dots."""
    artists = []
    for ld, (x, y) in zip(model.links, points):
        color = "tab:blue" if ld.modes is not None else "0.35"
        artists += ax.plot(x, y, color=style.get("color", color), lw=style.get("lw", 2.0), alpha=style.get("alpha", 1.0))
    jx = [p[0][0] for p in points] + [points[-1][0][-1]]
    jy = [p[1][0] for p in points] + [points[-1][1][-1]]
    artists += ax.plot(jx, jy, "o", color="k", ms=3, alpha=style.get("alpha", 1.0))
    return artists


def motion_instants(result: "SimulationResult", count: int) -> NDArray[np.intp]:
    """``count`` output indices spread evenly along the motion, not along time: equal steps of the distance the
    end effector travels plus the change of every tip deflection (so a fast phase gets more instants, and the
    spacing does not lock onto a vibration period), with the first, the last and the peak-deflection instant."""
    nt = result.t.size
    if nt == 0:
        return np.zeros(0, dtype=np.intp)
    n = result.physical.n_joints
    out = result.outputs
    ds = np.hypot(np.diff(out[f"x_tip_{n}"]), np.diff(out[f"y_tip_{n}"]))
    w = [result.tip_deflection(j) for j in result.flexible_links]
    for wj in w:
        ds = ds + np.abs(np.diff(wj))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    if s[-1] <= 0.0:
        idx = snapshot_indices(nt, count)
    else:
        idx = np.searchsorted(s, np.linspace(0.0, s[-1], max(2, count - 1)))
    extra = [int(np.argmax(np.max(np.abs(np.array(w)), axis=0)))] if w else []
    return np.unique(np.clip(np.concatenate([idx, extra, [0, nt - 1]]), 0, nt - 1).astype(np.intp))


def plot_snapshots(
    result: "SimulationResult", path: str | os.PathLike, count: int = 8, magnify: float | None = None
) -> Path:
    """One stroboscopic panel: the deformed arm at about ``count`` instants chosen along the motion
    (:func:`motion_instants`), fading from light (early) to dark (late), the peak-deflection instant in red;
    the deflection magnification is in the title."""
    model = result.physical
    mag = auto_magnify(result) if magnify is None else float(magnify)
    idx = motion_instants(result, count)
    frames = [arm_points(model, result.q[k], mag) for k in idx]
    fig = new_figure(6.5, 5.0)
    ax = fig.add_subplot()
    peak = None
    if result.flexible_links and idx.size:
        w = np.max(np.abs(np.array([result.tip_deflection(j) for j in result.flexible_links])), axis=0)
        peak = int(np.argmax(w))
    for n, (k, pts) in enumerate(zip(idx, frames)):
        alpha = 0.25 + 0.75 * n / max(1, len(frames) - 1)
        if k == peak:
            draw_arm(ax, pts, model, color="tab:red", alpha=1.0)
            ax.plot([], [], color="tab:red", label=f"peak deflection, t = {result.t[k]:.3g} s")
        else:
            draw_arm(ax, pts, model, alpha=alpha)
    if frames:
        x0, x1, y0, y1 = _extent(frames)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.legend(fontsize=8, loc="best")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    times = ", ".join(f"{result.t[k]:.3g}" for k in idx)
    ax.set_title(f"{_name(result)}: the arm at {idx.size} instants (light to dark), deflection ×{mag:g}\n"
                 f"t = {times} s", fontsize=9)
    return save_figure(fig, path)


#: Largest number of frames of an animation.
MAX_FRAMES = 100


def arm_frames(result: "SimulationResult", max_frames: int = MAX_FRAMES, magnify: float | None = None):
    """The figure of an animation of the arm and its frame function: (fig, update(n), number of frames), at most
    ``max_frames`` evenly spaced output times, the deflection magnified (stated in the title), the tip's trace."""
    if result.t.size == 0:
        raise ValueError("the result has no output times to animate")
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise ValueError(f"max_frames = {max_frames!r} is not allowed; expected an integer >= 1")
    model = result.physical
    mag = auto_magnify(result) if magnify is None else float(magnify)
    idx = snapshot_indices(result.t.size, max_frames)
    frames = [arm_points(model, result.q[k], mag) for k in idx]
    x0, x1, y0, y1 = _extent(frames)
    fig = new_figure(5.0, 5.0 * max(0.4, min(2.0, (y1 - y0) / max(x1 - x0, 1e-9))))
    ax = fig.add_subplot()
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    lines = []
    for ld in model.links:
        color = "tab:blue" if ld.modes is not None else "0.35"
        (line,) = ax.plot([], [], color=color, lw=2.5)
        lines.append(line)
    (joints,) = ax.plot([], [], "o", color="k", ms=4)
    (trace,) = ax.plot([], [], color="tab:red", lw=0.8, alpha=0.6)
    name = _name(result)
    title = ax.set_title("", fontsize=9)
    tips = np.array([[f[-1][0][-1], f[-1][1][-1]] for f in frames])

    def update(n: int):
        pts = frames[n]
        for line, (x, y) in zip(lines, pts):
            line.set_data(x, y)
        joints.set_data([p[0][0] for p in pts] + [pts[-1][0][-1]], [p[1][0] for p in pts] + [pts[-1][1][-1]])
        trace.set_data(tips[: n + 1, 0], tips[: n + 1, 1])
        title.set_text(f"{name}: t = {result.t[idx[n]]:.3f} s, deflection ×{mag:g}")
        return [*lines, joints, trace, title]

    update(len(frames) - 1)
    fig.canvas.draw()  # lay the figure out once (widest title), then freeze the layout: faster frames
    fig.set_layout_engine("none")
    return fig, update, len(frames)


class ArmAnimation:
    """An animation of a result that shows itself in a notebook (a JavaScript player: no ffmpeg needed);
    ``flexarm.animate.animate_result(result, path)`` writes it as a GIF or MP4."""

    def __init__(self, result: "SimulationResult", max_frames: int = MAX_FRAMES, fps: int = 20,
                 magnify: float | None = None) -> None:
        from matplotlib.animation import FuncAnimation

        self.figure, self._update, self.n_frames = arm_frames(result, max_frames, magnify)
        self.animation = FuncAnimation(self.figure, self._update, frames=self.n_frames, interval=1000.0 / fps,
                                       blit=False)

    def _repr_html_(self) -> str:
        return self.animation.to_jshtml()


def plot_simulation(result: "SimulationResult", directory: str | os.PathLike) -> list[Path]:
    """Write joints.png, tip_deflection.png, torques.png, snapshots.png and, when the scenario has sensors,
    sensors.png (each sensor in its unit) into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    written = [
        plot_joints(result, d / "joints.png"),
        plot_tip_deflection(result, d / "tip_deflection.png"),
        plot_torques(result, d / "torques.png"),
        plot_snapshots(result, d / "snapshots.png"),
    ]
    if result.sensor_labels:
        written.append(save_figure(signals_figure(result, list(result.sensor_labels)), d / "sensors.png"))
    return written


# --------------------------------------------------------------------------- linear models


def plot_frequencies_vs_angle(angles: NDArray, frequencies: dict[str, NDArray], path: str | os.PathLike,
                              title: str = "", joint: int = 2, clamped: Sequence[float] = (),
                              xlabel: str | None = None) -> Path:
    """Flexible-mode frequencies (Hz) over joint ``joint``'s angle (or any parameter, ``xlabel``): a panel per
    mode on linear axes, so that a change of a few per cent shows; one line style per model, the clamped-link
    frequency of that mode dashed grey for reference."""
    n_modes = max(np.asarray(f).shape[1] for f in frequencies.values())
    fig = new_figure(7.0, 1.0 + 2.2 * n_modes)
    axes = fig.subplots(n_modes, 1, sharex=True, squeeze=False)[:, 0]
    styles = ["-", "--", ":", "-."]
    for k, ax in enumerate(axes):
        for s, (label, f) in enumerate(frequencies.items()):
            f = np.asarray(f)
            if k < f.shape[1]:
                ax.plot(angles, f[:, k], styles[s % 4], color=f"C{s}", lw=1.3, label=label)
        if k < len(clamped):
            ax.axhline(clamped[k], color="0.5", lw=0.8, ls=(0, (2, 3)), label="clamped link")
        ax.set_ylabel(f"mode {k + 1} (Hz)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel(xlabel or f"θ{joint} (rad)")
    axes[0].set_title(title or "natural frequencies of the coupled arm vs configuration", fontsize=10)
    return save_figure(fig, path)


def plot_bode(frequencies_hz: NDArray, responses: dict[str, dict[str, NDArray]], path: str | os.PathLike,
              title: str = "", units: dict[str, str] | None = None) -> Path:
    """Bode plots: one column per transfer path (e.g. "tau_2 → w_tip_2"), magnitude (in ``units[path]``, e.g.
    "m/(N m)") and phase, one line per model (the dictionary's labels, e.g. "full, 10 modes", "AIM 1 of 3")."""
    paths = list(next(iter(responses.values())))
    fig = new_figure(4.2 * len(paths) + 0.8, 6.0)
    axes = fig.subplots(2, len(paths), squeeze=False, sharex=True)
    for c, name in enumerate(paths):
        for s, (label, resp) in enumerate(responses.items()):
            H = resp[name]
            axes[0, c].loglog(frequencies_hz, np.abs(H), ["-", "--", ":", "-."][s % 4], lw=1.2, label=label)
            axes[1, c].semilogx(frequencies_hz, np.degrees(np.unwrap(np.angle(H))), ["-", "--", ":", "-."][s % 4],
                                lw=1.2, label=label)
        axes[0, c].set_title(name, fontsize=9)
        axes[0, c].set_ylabel(f"|H| ({units[name]})" if units and name in units else "|H|")
        axes[1, c].set_ylabel("phase (deg)")
        axes[1, c].set_xlabel("frequency (Hz)")
        for ax in axes[:, c]:
            ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def _tip_panels(axes, res, name: str, other, other_name: str) -> None:
    """Every flexible link's tip deflection (mm) of ``res`` on its panel, a comparison run's dashed."""
    for ax, j in zip(axes, res.flexible_links):
        ax.plot(res.t, 1e3 * res.tip_deflection(j), lw=1.2, label=f"link {j} {name}")
        if other is not None:
            ax.plot(other.t, 1e3 * other.tip_deflection(j), "--", lw=1.0, label=f"link {j} {other_name}")
        ax.set_ylabel("tip deflection (mm)")


def plot_control(report, path: str | os.PathLike) -> Path:
    """A controller run: joint angles with their reference (and the unshaped move, dotted, when it was
    shaped), the torques, and every flexible link's tip deflection; the PD baseline dashed."""
    res, base = report.result, report.baseline
    links = res.flexible_links
    fig = new_figure(7.5, 2.4 * (2 + len(links)) + 0.6)
    axes = fig.subplots(2 + len(links), 1, squeeze=False, sharex=True)[:, 0]
    kind = report.settings.type.upper()
    for i in range(res.theta.shape[0]):
        (line,) = axes[0].plot(res.t, res.theta[i], lw=1.2, label=f"θ{i + 1} {kind}")
        color = line.get_color()
        if base is not None:
            axes[0].plot(base.t, base.theta[i], "--", color=color, lw=1.0, label=f"θ{i + 1} PD, equal bandwidth")
        if report.reference is not None:
            axes[0].plot(res.t, report.reference[i], color=color, ls=(0, (4, 2)), lw=0.8, alpha=0.7,
                         label=f"θ{i + 1} reference")
        if report.unshaped_reference is not None:
            axes[0].plot(res.t, report.unshaped_reference[i], color="0.5", ls=":", lw=0.9,
                         label=f"θ{i + 1} reference before shaping")
        axes[1].plot(res.t, res.tau[i], color=color, lw=1.2, label=f"τ{i + 1} {kind}")
        if base is not None:
            axes[1].plot(base.t, base.tau[i], "--", color=color, lw=1.0, label=f"τ{i + 1} PD")
    axes[0].set_ylabel("joint angle (rad)")
    axes[1].set_ylabel("torque (N m)")
    _tip_panels(axes[2:], res, kind, base, "PD, equal bandwidth")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t (s)")
    shaper = report.info.get("shaper")
    extra = f", {shaper['kind'].upper()} shaper at {shaper['frequency_hz']:.3g} Hz" if shaper else ""
    fig.suptitle(f"{report.result.attrs.get('scenario', '')} {kind} on {report.info['plant']}{extra}", fontsize=9)
    return save_figure(fig, path)


def plot_plan(report, path: str | os.PathLike) -> Path:
    """A plan checked on the plant: its torques with their limits, the joint angles with the target, every
    flexible link's tip deflection with the residual band; the ZVD-shaped PD move of the same target dashed."""
    res, pd = report.result, report.pd_result
    ps = report.settings
    links = res.flexible_links
    fig = new_figure(7.5, 2.4 * (2 + len(links)) + 0.6)
    axes = fig.subplots(2 + len(links), 1, squeeze=False, sharex=True)[:, 0]
    for i in range(res.theta.shape[0]):
        (line,) = axes[0].step(report.t, np.append(report.torque[:, i], 0.0), where="post", lw=1.2,
                               label=f"τ{i + 1} plan")
        color = line.get_color()
        axes[0].axhline(ps.torque_limit[i], color=color, lw=0.6, ls=":")
        axes[0].axhline(-ps.torque_limit[i], color=color, lw=0.6, ls=":")
        axes[1].plot(res.t, res.theta[i], color=color, lw=1.2, label=f"θ{i + 1} plan")
        axes[1].axhline(ps.target[i], color=color, lw=0.6, ls=":")
        if pd is not None:
            axes[0].plot(pd.t, pd.tau[i], "--", color=color, lw=1.0, label=f"τ{i + 1} ZVD-shaped PD")
            axes[1].plot(pd.t, pd.theta[i], "--", color=color, lw=1.0, label=f"θ{i + 1} ZVD-shaped PD")
    axes[0].set_ylabel("torque (N m)")
    axes[1].set_ylabel("joint angle (rad)")
    _tip_panels(axes[2:], res, "plan", pd, "ZVD-shaped PD")
    for ax in axes[2:]:
        for sign in (1, -1):
            ax.axhline(sign * 1e3 * ps.residual_vibration, color="0.4", lw=0.6, ls=":")
    for ax in axes:
        ax.axvline(report.info["move_time_s"], color="0.6", lw=0.6)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t (s)")
    info = report.info
    fig.suptitle(f"{res.attrs.get('scenario', '')}: {info['objective']}-optimal plan of {info['move_time_s']:.3g} s\n"
                 f"on {info['planning_model']}, checked on {info['plant']}", fontsize=9)
    return save_figure(fig, path)


# --------------------------------------------------------------------------- measurements


def plot_log_comparison(cmp, path: str | os.PathLike, title: str = "", fitted=None) -> Path:
    """Per sensor: the log and the model overlaid (and a fitted model dashed), and their difference below."""
    names = list(cmp.metrics)
    fig = new_figure(7.5, 2.2 * 2 * len(names) + 0.6)
    axes = fig.subplots(2 * len(names), 1, squeeze=False, sharex=True)[:, 0]
    for k, name in enumerate(names):
        m = cmp.masks[name]
        t, y, yhat = cmp.t[m], cmp.measured[name][m], cmp.model[name][m]
        unit = cmp.units.get(name, "")
        ax, rx = axes[2 * k], axes[2 * k + 1]
        ax.plot(t, y, color="0.2", lw=0.9, label="log")
        ax.plot(t, yhat, color="tab:blue", lw=1.1, label="model")
        rx.plot(t, y - yhat, color="tab:blue", lw=0.9, label="log − model")
        if fitted is not None and name in fitted.model:
            ax.plot(t, fitted.model[name][m], "--", color="tab:red", lw=1.1, label="fitted model")
            rx.plot(t, y - fitted.model[name][m], color="tab:red", lw=0.9, label="log − fitted")
        met = cmp.metrics[name]
        ax.set_title(f"{name}: fit {met['fit_percent']:.2f} %, NRMS {met['nrms']:.3g}", fontsize=9)
        ax.set_ylabel(f"{name} ({unit})" if unit else name)
        rx.set_ylabel(f"difference ({unit})" if unit else "difference")
        ax.legend(fontsize=7)
        rx.legend(fontsize=7)
        for a in (ax, rx):
            a.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


# --------------------------------------------------------------------------- sweeps


def _axis_label(name: str) -> str:
    from .schema import parameter_unit

    unit = parameter_unit(name)
    return f"{name} ({unit})" if unit and unit != "1" else name


def plot_sweep(ds, metric: str, path: str | os.PathLike) -> Path:
    """A sweep's metric against its one parameter (a line), or over two (a heat map: a cell per case, centred on
    its grid values, failed cells marked ×); a sample as a scatter. Parameters are labelled with their units,
    lengths drawn in mm; a third parameter's slice is named in the title."""
    import json

    names = json.loads(ds.attrs["parameters"])
    fig = new_figure()
    ax = fig.add_subplot()
    unit = ds[metric].attrs.get("units", "")
    v = ds[metric]
    scale = 1.0
    if unit == "m":
        scale, unit = 1e3, "mm"
    label = f"{metric} ({unit})" if unit and unit != "1" else metric
    status = ds["status"]
    where = ""
    if "case" in ds.dims:
        sc = ax.scatter(ds[names[0]].values, ds[names[1]].values if len(names) > 1 else scale * v.values,
                        c=scale * v.values if len(names) > 1 else None, s=8)
        failed = status.values != 0
        if failed.any() and len(names) > 1:
            ax.scatter(ds[names[0]].values[failed], ds[names[1]].values[failed], marker="x", color="k", s=20,
                       label="failed")
            ax.legend(fontsize=8)
        ax.set_xlabel(_axis_label(names[0]))
        ax.set_ylabel(_axis_label(names[1]) if len(names) > 1 else label)
        if len(names) > 1:
            fig.colorbar(sc, ax=ax, label=label)
    elif len(names) == 1:
        x = ds[names[0]].values
        ax.plot(x, scale * v.values, marker="o", ms=3)
        failed = status.values != 0
        if failed.any():
            ax.plot(x[failed], np.zeros(failed.sum()), "x", color="k", label="failed")
            ax.legend(fontsize=8)
        ax.set_xlabel(_axis_label(names[0]))
        ax.set_ylabel(label)
    else:
        extra = names[2:]
        if extra:
            at = {n: 0 for n in extra}
            v, status = v.isel(at), status.isel(at)
            where = " at " + ", ".join(f"{n} = {float(ds[n].values[0]):g} (1 of {ds[n].size})" for n in extra)
        x, y = ds[names[0]].values, ds[names[1]].values
        mesh = ax.pcolormesh(x, y, scale * v.values.T, shading="nearest", edgecolors="w", linewidth=0.3)
        fig.colorbar(mesh, ax=ax, label=label)
        bad = np.argwhere(status.values != 0)
        if bad.size:
            ax.plot(x[bad[:, 0]], y[bad[:, 1]], "x", color="k", ms=6, label="failed")
            ax.legend(fontsize=8)
        for axis, vals in ((ax.xaxis, x), (ax.yaxis, y)):
            if vals.size <= 12:
                axis.set_ticks(vals)
        ax.set_xlabel(_axis_label(names[0]))
        ax.set_ylabel(_axis_label(names[1]))
    ax.grid(alpha=0.3)
    swept = " × ".join(names)
    ax.set_title(f"sweep of {swept}: {label}{where}", fontsize=9)
    return save_figure(fig, path)