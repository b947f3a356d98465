"""Progress and clean interruption of a run.

A :class:`RunMonitor` wraps one integration. It shows progress over simulated time — a bar when
stderr is a terminal, else a line every :data:`LINE_EVERY` seconds on the ``flexarm`` logger (on stderr
when nothing else handles it) — and turns the first SIGINT (Ctrl-C) or SIGTERM into a request to stop:
the integrators finish the step they are in and the run returns what it has computed, marked
interrupted. A second Ctrl-C aborts at once (KeyboardInterrupt). Signals are only caught in the main
thread, and by the library only during the integration: afterwards :func:`raise_if_stopped` hands the stop
to the caller (the library raises :class:`Interrupted` or :class:`Terminated` carrying the result, partial or,
for a signal in the run's last stretch, complete). The command line holds a :class:`StopSignals` over the
whole command, so a signal between runs or while the results are written is kept too: it asks for the
results and exits with 130 or 143 once they are written.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from types import FrameType
from typing import Literal

__all__ = ["RunMonitor", "StopSignals", "LINE_EVERY", "Progress", "progress_line", "Interrupted", "Terminated", "SIGNAL_POLICIES",
           "raise_if_stopped"]

#: seconds between progress lines when stderr is not a terminal.
LINE_EVERY = 5.0
#: ``progress`` of :func:`~flexarm.simulation.simulate.simulate`: False/None (off), True (a bar in a
#: terminal, lines otherwise), "bar", "lines".
Progress = bool | None | Literal["bar", "lines"]

log = logging.getLogger("flexarm.progress")

#: what a run does after a signal stopped it: "raise" (the library's default: the partial result is built, then
#: :class:`Interrupted` or :class:`Terminated` carries it to the caller) or "return" (the command line: the
#: result is returned, marked interrupted, and the caller decides).
SIGNAL_POLICIES = ("raise", "return")


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped a run: ``result`` holds what was computed (marked interrupted)."""

    def __init__(self, result) -> None:
        super().__init__(result.message)
        self.result = result


class Terminated(SystemExit):
    """SIGTERM stopped a run: ``result`` holds what was computed; uncaught, the process exits with 143."""

    def __init__(self, result) -> None:
        super().__init__(128 + signal.SIGTERM)
        self.result = result


def raise_if_stopped(result, on_signal: str):
    """Return ``result``, or with ``on_signal = "raise"`` raise :class:`Interrupted` / :class:`Terminated` with it
    when a signal came during the run (``result.attrs["stop_signal"]``): it stopped the run, which is then marked
    interrupted, or it came in the run's last stretch, which had already reached the end. A library never keeps
    a signal its caller expects to end the process."""
    if on_signal not in SIGNAL_POLICIES:
        raise ValueError(f"on_signal = {on_signal!r} is not allowed; expected one of {', '.join(SIGNAL_POLICIES)}")
    stop = result.attrs.get("stop_signal")
    if stop is None or on_signal == "return":
        return result
    raise Terminated(result) if stop == "SIGTERM" else Interrupted(result)


class StopSignals:
    """While entered (a context manager), SIGINT and SIGTERM (or ``signals``) are a request to stop: the first
    sets :attr:`stop_signal` ("SIGINT" or "SIGTERM"), a second Ctrl-C raises KeyboardInterrupt and a second
    SIGTERM SystemExit(143). The previous handlers come back on exit. Signals are only caught in the main thread.

    The work checks :attr:`stopped` at places where it can stop cleanly: an exception raised by the handler
    would land wherever the main thread is (inside a library's own event loop, say).

    Nested inside another (a run inside a command that writes its results afterwards), one entered after the
    outer one has caught a signal starts stopped, and a signal it catches is the outer one's too once it exits:
    a Ctrl-C between two runs, or in a run's last stretch, is not lost.
    """

    def __init__(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.signals = tuple(signals)
        self.stop_signal: str | None = None
        self._old: dict[int, object] = {}
        self._outer: StopSignals | None = None

    @property
    def stopped(self) -> bool:
        """True once a signal asked the work to stop."""
        return self.stop_signal is not None

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.stop_signal is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # the second Ctrl-C: abort now
        if self.stop_signal is not None and signum == signal.SIGTERM:
            raise SystemExit(128 + signal.SIGTERM)  # a second SIGTERM (a supervisor insisting): exit now
        self.stop_signal = signal.Signals(signum).name

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for sig in self.signals:
                try:
                    self._old[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):  # pragma: no cover - e.g. an embedded interpreter
                    pass
            outer = getattr(self._old.get(signal.SIGINT), "__self__", None)
            self._outer = outer if isinstance(outer, StopSignals) else None
            if self._outer is not None and self.stop_signal is None:
                self.stop_signal = self._outer.stop_signal  # (a signal the outer one caught before this started)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()
        if self._outer is not None and self._outer.stop_signal is None:
            self._outer.stop_signal = self.stop_signal
        self._outer = None


class RunMonitor(StopSignals):
    """Progress display and stop requests (:class:`StopSignals`) for one run over [t0, t1] (a context manager)."""

    def __init__(self, progress: Progress, label: str, t0: float, t1: float, time_limit: float | None = None) -> None:
        if progress not in (None, False, True, "bar", "lines"):
            raise ValueError(f"progress = {progress!r} is not allowed; expected False, True, 'bar' or 'lines'")
        super().__init__()
        self.time_limit = time_limit  # s of wall time from start_clock (entering, or after loading), or None
        self.timed_out = False
        self._deadline: float | None = None
        mode = "off" if not progress else progress
        if mode is True:
            mode = "bar" if sys.stderr.isatty() else "lines"
        self.mode = mode
        self.label, self.t0, self.t1 = label, float(t0), float(t1)
        self._bar = None
        self._start = self._last = 0.0

    @property
    def stopped(self) -> bool:
        """True once a signal asked the run to stop, or its time limit ran out (:attr:`timed_out`)."""
        if self.stop_signal is None and not self.timed_out and self._deadline is not None \
                and time.monotonic() > self._deadline:
            self.timed_out = True
        return self.stop_signal is not None or self.timed_out

    def start_clock(self) -> None:
        """The time limit counts from now (the compiled loops: once the kernels are loaded)."""
        self._deadline = None if self.time_limit is None else time.monotonic() + self.time_limit

    def __enter__(self) -> "RunMonitor":
        super().__enter__()
        self._start = self._last = time.monotonic()
        self.start_clock()
        if self.mode == "bar":
            from rich.progress import Progress as Bar

            self._bar = Bar(transient=True)
            self._task = self._bar.add_task(f"simulating {self.label}", total=self.t1 - self.t0)
            self._bar.start()
        elif self.mode == "lines":
            self._line(f"simulating {self.label}: t = {self.t0:.6g} … {self.t1:.6g} s")
        return self

    def __exit__(self, *exc) -> None:
        self._deadline = None  # (what the run built afterwards does not time it out)
        if self._bar is not None:
            self._bar.stop()
        super().__exit__(*exc)

    # -- progress
    def update(self, t: float) -> None:
        """The run has reached time ``t`` (s)."""
        if self._bar is not None:
            self._bar.update(self._task, completed=t - self.t0)
        elif self.mode == "lines":
            now = time.monotonic()
            if now - self._last >= LINE_EVERY:
                self._last = now
                frac = (t - self.t0) / (self.t1 - self.t0)
                self._line(f"simulating {self.label}: t = {t:.6g} s of {self.t1:.6g} s ({100 * frac:.0f} %), "
                           f"{now - self._start:.0f} s elapsed")

    @staticmethod
    def _line(text: str) -> None:
        progress_line(text)


def progress_line(text: str) -> None:
    """A progress line on the ``flexarm`` logger, or on stderr when nothing handles it."""
    if log.hasHandlers() and log.isEnabledFor(logging.INFO):
        log.info(text)
    else:
        print(text, file=sys.stderr, flush=True)
