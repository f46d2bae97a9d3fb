"""Progress of a long command, readable in a terminal and in a log.

:func:`progress_bar` gives a tqdm bar when its stream is a terminal. Otherwise (stderr piped
to a log file, a batch job's output) a carriage-return bar would write hundreds of updates
on one "line"; :class:`LogProgress` writes a plain line instead every 10% of the total or
every 30 s, whichever comes first, and one at the end. Both have the same interface
(``update``, ``set_postfix_str``, ``close``, a context manager), so a command uses either
without knowing which. Every command that runs long takes ``--no-progress`` to silence it.
"""

from __future__ import annotations

import sys
import time

#: A plain line at least every this fraction of the total...
LOG_FRACTION = 0.1
#: ...or every this many seconds of wall time, whichever comes first.
LOG_SECONDS = 30.0


def progress_bar(total, desc, unit, *, enabled=True, stream=None, value_format="{:.0f}",
                 **tqdm_options):
    """A progress reporter over ``total`` units: tqdm on a terminal, plain lines in a log.

    Parameters
    ----------
    total : float
        The amount of work (frames, runs, simulated seconds).
    desc, unit : str
        What is progressing and its unit, e.g. ``"export-vtk"``, ``"frame"``.
    enabled : bool
        False: a reporter that says nothing (``--no-progress``).
    stream : file, optional
        Where to write (default ``sys.stderr``).
    value_format : str
        How the log lines write the amount done and the total (``"{:.4g}"`` for times).
    **tqdm_options
        Passed to tqdm on a terminal (``bar_format``, ``mininterval``, ...).
    """
    stream = sys.stderr if stream is None else stream
    if not enabled:
        return LogProgress(total, desc, unit, stream=None)
    if _is_terminal(stream):
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=stream, dynamic_ncols=True,
                    **tqdm_options)
    return LogProgress(total, desc, unit, stream=stream, value_format=value_format)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class LogProgress:
    """Plain progress lines for a log: ``desc: 40% (8/20 frame), 12 s elapsed, about 18 s
    left [postfix]``, every :data:`LOG_FRACTION` of the total or :data:`LOG_SECONDS`, and
    once when closed. ``stream=None`` writes nothing."""

    def __init__(self, total, desc, unit, *, stream, value_format="{:.0f}", clock=None):
        self.total, self.desc, self.unit = float(total), desc, unit
        self.stream, self.value_format = stream, value_format
        self.clock = time.monotonic if clock is None else clock
        self.n, self.postfix, self.closed = 0.0, "", False
        self.start = self._last_time = self.clock()
        self._last_fraction, self._written = 0.0, None

    def update(self, amount=1) -> None:
        """Count ``amount`` more units done; write a line when one is due."""
        self.n += amount
        now = self.clock()
        fraction = self.n / self.total if self.total > 0 else 1.0
        if (fraction - self._last_fraction >= LOG_FRACTION - 1e-12
                or now - self._last_time >= LOG_SECONDS):
            self._write(now)
            self._last_fraction, self._last_time = fraction, now

    def set_postfix_str(self, text, refresh=False) -> None:  # noqa: ARG002 (tqdm's signature)
        """Text shown after the numbers (e.g. the time step), as tqdm's postfix."""
        self.postfix = str(text)

    def close(self) -> None:
        """The last line (once)."""
        if not self.closed:
            self.closed = True
            if self._written != self.n:  # the last state not yet written
                self._write(self.clock())

    def _write(self, now) -> None:
        self._written = self.n
        if self.stream is None:
            return
        elapsed = now - self.start
        fraction = min(self.n / self.total, 1.0) if self.total > 0 else 1.0
        left = elapsed * (1 - fraction) / fraction if fraction > 0 else float("nan")
        done, total = (self.value_format.format(v) for v in (self.n, self.total))
        line = (f"{self.desc}: {100 * fraction:3.0f}% ({done}/{total} {self.unit}), "
                f"{elapsed:.0f} s elapsed, about {left:.0f} s left")
        print(f"{line} [{self.postfix}]" if self.postfix else line, file=self.stream,
              flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
