"""The progress line of ``certinit certify`` / ``audit`` on a terminal, and the log handler that keeps log lines
off it.

Why not ``click.progressbar``: its ETA is ``elapsed / done × remaining`` frozen between updates (pairs finish in
bursts, so near the end it was 10–40 s off), it shows no rate, and a log line or the Ctrl-C message written while
it is drawn ends up glued to it. Here the rate comes from the recent completions, the line is redrawn every
second (the ETA counts down between completions), and every log record first clears the line.
"""

from __future__ import annotations

import collections
import logging
import sys
import threading
import time
from typing import Callable, Deque, Dict, Optional, Protocol, TextIO

from certinit.runner.pool import RATE_WINDOW, eta_seconds, rate_per_second

class ProgressState(Protocol):
    """What the library's progress objects (certinit.runner.project.Progress, certinit.audit.AuditProgress) offer."""

    total: int
    done: int
    counts: Dict[str, int]


def format_duration(s: Optional[float]) -> str:
    if s is None:
        return "?"
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class ProgressLine:
    """``[####......] 12/55 pairs · 0.84 pairs/s · ETA 51 s · <counts>`` on one terminal line (stderr).

    Called with the library's progress object (``total``, ``done``, ``counts``) after every item; disabled, it
    does nothing. A daemon thread redraws it once a second."""

    def __init__(self, enabled: bool, describe: Callable[[dict], str], unit: str = "pairs",
                 stream: Optional[TextIO] = None) -> None:
        self.enabled = enabled
        self._describe = describe
        self._unit = unit
        self._stream = sys.stderr if stream is None else stream
        self._lock = threading.RLock()
        self._p: Optional[ProgressState] = None
        self._started = time.perf_counter()
        self._completions: Deque[float] = collections.deque(maxlen=RATE_WINDOW)
        self._drawn = False
        self._closed = False
        self._ticker: Optional[threading.Thread] = None

    def __call__(self, p: ProgressState) -> None:
        if not self.enabled:
            return
        with self._lock:
            if self._p is None:
                self._ticker = threading.Thread(target=self._tick, name="certinit-progress", daemon=True)
                self._ticker.start()
            self._p = p
            self._completions.append(time.perf_counter())
            self._draw()

    def text(self, now: Optional[float] = None) -> str:
        p = self._p
        if p is None:  # nothing reported yet (_draw never gets here then)
            return ""
        now = time.perf_counter() if now is None else now
        width = 20
        filled = int(width * p.done / p.total) if p.total else width
        rate = rate_per_second(p.done, self._started, self._completions)
        eta = eta_seconds(p.done, p.total, self._started, self._completions, now)
        rate_s = "?" if rate is None else (f"{rate:.2f}" if rate < 10 else f"{rate:.0f}")
        return (f"[{'#' * filled}{'.' * (width - filled)}] {p.done}/{p.total} {self._unit} · "
                f"{rate_s} {self._unit}/s · ETA {format_duration(eta)} · {self._describe(p.counts)}")

    def _draw(self) -> None:
        if self._p is None or self._closed:
            return
        self._stream.write("\r\x1b[K" + self.text())
        self._stream.flush()
        self._drawn = True

    def clear(self) -> None:
        """Erase the line (before a log record); :meth:`redraw` puts it back."""
        with self._lock:
            if self._drawn:
                self._stream.write("\r\x1b[K")
                self._stream.flush()
                self._drawn = False

    def redraw(self) -> None:
        with self._lock:
            self._draw()

    def _tick(self) -> None:
        while not self._closed:
            time.sleep(1.0)
            with self._lock:
                self._draw()

    def close(self) -> None:
        """Leave the last state on its own line: whatever is written next starts on a new line."""
        with self._lock:
            if self._drawn:
                self._stream.write("\n")
                self._stream.flush()
                self._drawn = False
            self._closed = True


class BarAwareHandler(logging.StreamHandler):
    """A stderr handler that clears the progress line before each record and redraws it after."""

    bar: Optional[ProgressLine] = None

    def emit(self, record: logging.LogRecord) -> None:
        bar = self.bar
        if bar is None:
            super().emit(record)
            return
        with bar._lock:
            bar.clear()
            super().emit(record)
            bar.redraw()
