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
from numpy.typing import ArrayLike, NDArray

from .io import atomic_path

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


def arm_points(model: "Model", q: ArrayLike, magnify: float = 1.0, n: int = 30) -> list[tuple[NDArray, NDArray]]:
    """Points of every link of the arm at coordinates ``q``, in the base frame.

    Parameters
    ----------
    model : the (full) model whose coordinates ``q`` are.
    q : (n_q,) joint angles and modal coordinates.
    magnify : factor on the modal coordinates (the elastic deformation is drawn ``magnify`` times
        larger; 1 gives the true geometry).
    n : number of points per flexible link.

    Returns
    -------
    list of (x, y) arrays, one per link, base to tip: a straight segment for a rigid link, the
    points o + R(α)[x + u(x), w(x)] of a flexible link (u the axial foreshortening of the model when
    ``geometric_stiffening``). Each link's base angle is α_i = α_{i-1} + θ_i, plus the tip slope
    w'(L) of the previous flexible link when ``arm.tip_slope_coupling``; so with ``magnify=1`` the
    last point is ``model.tip_position(q)``.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != model.n_q:
        raise ValueError(f"q has {q.size} entries; the model has n_q = {model.n_q}")
    q = q.copy()
    for ld in model.flexible:
        q[ld.modal] *= magnify
    arm = model.arm
    o = np.zeros(2)
    alpha = 0.0
    out: list[tuple[NDArray, NDArray]] = []
    for ld in model.links:
        alpha += q[ld.index]
        R = np.array([[math.cos(alpha), -math.sin(alpha)], [math.sin(alpha), math.cos(alpha)]])
        L = ld.link.length
        if ld.modes is None:
            x = np.array([0.0, L])
            w = np.zeros(2)
            u = np.zeros(2)
            slope = 0.0
        else:
            e = q[ld.modal]
            x = np.linspace(0.0, L, n)
            w = e @ ld.modes.shape(x)
            if arm.geometric_stiffening:
                G = ld.modes.slope_gram_at(x)
                u = -0.5 * np.einsum("i,xij,j->x", e, G, e)
            else:
                u = np.zeros_like(x)
            slope = float(ld.tip_slope @ e)
        pts = o[:, None] + R @ np.vstack([x + u, w])
        out.append((pts[0], pts[1]))
        o = pts[:, -1].copy()
        if ld.modes is not None and arm.tip_slope_coupling:
            alpha += slope
    return out


def _deflection_peak(result: "SimulationResult") -> float:
    """Largest |w(x)| (m) of any flexible link over the output times (21 points per link)."""
    model = result.physical
    q = result.q
    peak = 0.0
    for ld in model.flexible:
        if q.shape[0] == 0:
            continue
        w = model.deflection(q, ld.index + 1, np.linspace(0.0, ld.link.length, 21))
        peak = max(peak, float(np.nanmax(np.abs(w))))
    return peak


def auto_magnify(result: "SimulationResult", fraction: float = 0.08) -> float:
    """A round magnification that draws the peak deflection as ``fraction`` of the arm's reach (>= 1)."""
    reach = sum(link.length for link in result.physical.arm.links)
    peak = _deflection_peak(result)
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


def _name(result: "SimulationResult") -> str:
    return str(result.attrs.get("scenario", "simulation"))


def plot_joints(result: "SimulationResult", path: str | os.PathLike) -> Path:
    """Joint angles θ_i(t) (rad)."""
    th = result.theta
    return _time_plot(result.t, [(f"θ{i + 1}", th[i]) for i in range(th.shape[0])], "joint angle (rad)",
                      f"{_name(result)}: joint angles", path)


def plot_tip_deflection(result: "SimulationResult", path: str | os.PathLike) -> Path:
    """Tip deflection w_j(L, t) (mm) of every flexible link, in its base frame."""
    series = [(f"link {j}", 1e3 * result.tip_deflection(j)) for j in result.flexible_links]
    return _time_plot(result.t, series, "tip deflection (mm)", f"{_name(result)}: tip deflection", path)


def plot_torques(result: "SimulationResult", path: str | os.PathLike) -> Path:
    """Joint torques τ_i(t) (N m)."""
    tau = result.tau
    return _time_plot(result.t, [(f"τ{i + 1}", tau[i]) for i in range(tau.shape[0])], "torque (N m)",
                      f"{_name(result)}: joint torques", path)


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


def plot_snapshots(
    result: "SimulationResult", path: str | os.PathLike, count: int = 8, magnify: float | None = None
) -> Path:
    """A strip of ``count`` deformed-arm snapshots in the base frame (deflection magnified, factor in the title)."""
    model = result.physical
    mag = auto_magnify(result) if magnify is None else float(magnify)
    idx = snapshot_indices(result.t.size, count)
    q = result.q
    frames = [arm_points(model, q[k], mag) for k in idx]
    cols = max(1, idx.size)
    fig = new_figure(1.9 * cols + 0.5, 2.8)
    axes = fig.subplots(1, cols, squeeze=False)[0]
    if frames:
        x0, x1, y0, y1 = _extent(frames)
    for ax, k, pts in zip(axes, idx, frames):
        draw_arm(ax, pts, model)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_title(f"t = {result.t[k]:.3g} s", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{_name(result)}: arm snapshots, deflection ×{mag:g}", fontsize=10)
    return save_figure(fig, path)


def plot_simulation(result: "SimulationResult", directory: str | os.PathLike) -> list[Path]:
    """Write joints.png, tip_deflection.png, torques.png and snapshots.png into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return [
        plot_joints(result, d / "joints.png"),
        plot_tip_deflection(result, d / "tip_deflection.png"),
        plot_torques(result, d / "torques.png"),
        plot_snapshots(result, d / "snapshots.png"),
    ]
