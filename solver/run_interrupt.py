"""Ctrl-C during a run: caught by a latch and raised between steps, so that every
interrupt leaves a clean history (:func:`sigint_latch`)."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading


class SigintLatch:
    """Ctrl-C recorded by a signal handler: raised at once while ``immediate`` (start-up),
    and by :meth:`check` between steps once :meth:`hold` is called."""

    def __init__(self):
        self.caught = False
        self.immediate = True

    def __call__(self, signum, frame):
        self.caught = True
        if self.immediate:
            raise KeyboardInterrupt

    def hold(self):
        """From now on Ctrl-C is only recorded, and raised by :meth:`check`."""
        self.immediate = False

    def check(self):
        if self.caught:
            raise KeyboardInterrupt


@contextlib.contextmanager
def sigint_latch():
    """Catch Ctrl-C for the whole run; the loop raises it between steps.

    During start-up (building, compiling) the latch raises at once, like Python's own
    handler, and remembers it: an interrupt that lands in a ctypes callback of numba's
    compiler (llvmlite's object cache) is printed as "Exception ignored" and lost, and the
    run would go on; :meth:`SigintLatch.check` after start-up raises it again. From the
    first step on (:meth:`SigintLatch.hold`) it only records: an interrupt that lands
    inside numba-compiled code (which can call back into Python, e.g. to unpickle a
    constant) surfaces as a SystemError rather than a KeyboardInterrupt, and one inside a
    frame write would leave half a frame. Raised from :meth:`SigintLatch.check` after a
    step or a frame, every Ctrl-C is clean; it costs at most one step of latency. Outside
    the main thread (where signal handlers cannot be set) the latch never fires and Ctrl-C
    behaves as usual.
    """
    latch = SigintLatch()
    if threading.current_thread() is not threading.main_thread():
        yield latch
        return
    previous = signal.signal(signal.SIGINT, latch)
    previous_hook = sys.unraisablehook

    def quiet_interrupt(unraisable):
        # The swallowed interrupt the latch remembers: no "Exception ignored" traceback.
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            previous_hook(unraisable)

    sys.unraisablehook = quiet_interrupt
    try:
        yield latch
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = previous_hook
