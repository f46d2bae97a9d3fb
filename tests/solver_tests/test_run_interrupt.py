"""solver.run_interrupt: Ctrl-C raised at once during start-up, between steps after."""

import os
import signal
import threading

import pytest

from solver.run_interrupt import SigintLatch, sigint_latch


def test_the_latch_raises_at_once_until_held_then_on_check():
    latch = SigintLatch()
    with pytest.raises(KeyboardInterrupt):
        latch(signal.SIGINT, None)
    assert latch.caught
    held = SigintLatch()
    held.hold()
    held.check()  # nothing caught yet
    held(signal.SIGINT, None)  # recorded only
    with pytest.raises(KeyboardInterrupt):
        held.check()


def test_the_handler_is_installed_for_the_run_and_restored_after():
    before = signal.getsignal(signal.SIGINT)
    with sigint_latch() as latch:
        assert signal.getsignal(signal.SIGINT) is latch
        latch.hold()
        os.kill(os.getpid(), signal.SIGINT)  # a real Ctrl-C, recorded
        assert latch.caught
    assert signal.getsignal(signal.SIGINT) is before


def test_outside_the_main_thread_the_handler_is_left_alone():
    seen = {}

    def run():
        with sigint_latch() as latch:
            seen["handler"] = signal.getsignal(signal.SIGINT)
            seen["latch"] = latch

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert seen["handler"] is not seen["latch"]
