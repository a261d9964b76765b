"""Progress of many runs with an ETA: a tqdm bar on a terminal, plain lines otherwise.

Used by sweeps and the benchmark scripts. When stderr is not a terminal (a log file, CI)
a line is written at most every :data:`EVERY_S` seconds and at the end, never a bar.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

EVERY_S = 10.0  # [s] between plain progress lines


class Progress:
    """``with Progress(total, label) as bar: bar.update(1)``; says done, failed, ETA.

    ``unit`` names what is counted ("run" by default; a benchmark may count timed cases).
    """

    def __init__(
        self,
        total: int,
        label: str,
        *,
        enabled: bool = True,
        stream: TextIO | None = None,
        unit: str = "run",
    ) -> None:
        self.total, self.label, self.enabled, self.unit = total, label, enabled, unit
        self.stream = stream or sys.stderr
        self.done = self.failed = self.skipped = 0
        self._start = self._last = time.perf_counter()
        self._bar = None

    def __enter__(self) -> Progress:
        if self.enabled and self.stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=self.label, unit=self.unit, file=self.stream)
        return self

    def update(self, count: int = 1, *, failed: bool = False, skipped: bool = False) -> None:
        """``count`` more runs finished (``failed``: not ok; ``skipped``: done before)."""
        if count <= 0:
            return
        self.done += count
        self.failed += count if failed else 0
        self.skipped += count if skipped else 0
        if self._bar is not None:
            self._bar.update(count)
            self._bar.set_postfix(failed=self.failed, skipped=self.skipped, refresh=False)
        elif self.enabled and (time.perf_counter() - self._last >= EVERY_S or skipped):
            self._line()

    def __exit__(self, *exc_info: object) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            self._line()

    def eta(self) -> float | None:
        """Seconds left at the rate of the runs done here (skipped ones not counted)."""
        ran = self.done - self.skipped
        if ran <= 0:
            return None
        rate = (time.perf_counter() - self._start) / ran
        return rate * (self.total - self.done)

    def _line(self) -> None:
        self._last = time.perf_counter()
        eta = self.eta()
        self.stream.write(
            f"{self.label}: {self.done}/{self.total} {self.unit}s ({self.failed} not ok,"
            f" {self.skipped} done before), {self._last - self._start:.0f} s elapsed"
            f"{'' if eta is None else f', ETA {eta:.0f} s'}\n"
        )
        self.stream.flush()


class TimeProgress:
    """A simulation's progress, ``report(t)`` with its simulated time ``t``: one line
    rewritten in place on a terminal, plain lines at most every :data:`EVERY_S` seconds
    otherwise (a log file gets no carriage returns). :meth:`close` ends the line."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.terminal = self.stream.isatty()
        self._start = time.perf_counter()
        self._last: float | None = None
        self._written = False
        self._latest: tuple[float, float] | None = None  # (t, wall clock) of the last report
        self._printed: float | None = None  # t of the last plain line

    def __call__(self, t: float) -> None:
        now = time.perf_counter()
        self._latest = (t, now)
        if self.terminal:
            self.stream.write(f"\r{self._text(t, now)}")
        elif self._last is None or now - self._last >= EVERY_S:
            self.stream.write(f"{self._text(t, now)}\n")
            self._printed = t
        else:
            return
        self._last, self._written = now, True
        self.stream.flush()

    def _text(self, t: float, now: float) -> str:
        return f"{self.label}: t = {t:6.2f} s ({now - self._start:5.1f} s wall)"

    def close(self) -> None:
        """End the rewritten line (on a terminal, if anything was written); in a log, the
        last time reached, if the plain lines stopped short of it."""
        if self.terminal and self._written:
            self.stream.write("\n")
            self.stream.flush()
        elif self._written and self._latest is not None and self._latest[0] != self._printed:
            self.stream.write(f"{self._text(*self._latest)}\n")
            self.stream.flush()
            self._printed = self._latest[0]
