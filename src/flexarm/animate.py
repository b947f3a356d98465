"""Animation of a simulated arm: GIF (matplotlib's PillowWriter) or MP4 (FFMpegWriter, when ffmpeg is installed)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.animation import FFMpegWriter, PillowWriter, writers

from .io import atomic_path
from .plots import MAX_FRAMES, arm_frames

if TYPE_CHECKING:  # pragma: no cover
    from .simulation.simulate import SimulationResult

__all__ = ["animate_result", "MAX_FRAMES"]


def animate_result(
    result: "SimulationResult",
    path: str | os.PathLike,
    max_frames: int = MAX_FRAMES,
    fps: int = 20,
    magnify: float | None = None,
) -> Path:
    """Write an animation of the arm moving (at most ``max_frames`` evenly spaced output times).

    Parameters
    ----------
    result : the simulation result.
    path : output ``.gif``, or ``.mp4`` when ffmpeg is installed (written atomically).
    max_frames : frame limit (>= 1).
    fps : frames per second of the GIF.
    magnify : deflection magnification (default :func:`flexarm.plots.auto_magnify`); shown in the title.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"animation path {str(path)!r}: the extension must be .gif or .mp4")
    if suffix == ".mp4" and not writers.is_available("ffmpeg"):
        raise ValueError(f"animation path {str(path)!r}: writing MP4 needs ffmpeg, which is not installed")
    fig, update, n_frames = arm_frames(result, max_frames, magnify)
    path = Path(path)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)
    with tempfile.TemporaryDirectory() as tmpdir:
        gif = Path(tmpdir) / f"animation{suffix}"
        with writer.saving(fig, gif, dpi=80):  # one draw per frame (FuncAnimation.save draws twice)
            for n in range(n_frames):
                update(n)
                writer.grab_frame()
        with atomic_path(path) as tmp:
            shutil.copyfile(gif, tmp)
    return path
