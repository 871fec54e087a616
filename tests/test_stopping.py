"""SIGTERM raises Terminated (a KeyboardInterrupt) once FORGE's handler is in, and survives ray.init."""

from __future__ import annotations

import os
import signal
import time

import pytest

from forge import stopping
from forge.stopping import Terminated, sigterm_kept, stop_on_sigterm, stopped_by, stops_between_steps, stops_on_sigterm


@pytest.fixture
def sigterm_restored():
    before = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, before)
    stopping._received.clear()


def _install_foreign_handler() -> None:
    """What ray.init does to the driver: a handler of its own that exits without saving anything."""
    signal.signal(signal.SIGTERM, lambda signum, frame: (_ for _ in ()).throw(SystemExit(signum)))


def test_first_sigterm_raises_terminated_and_a_second_one_is_the_default(sigterm_restored):
    stop_on_sigterm()
    assert stops_on_sigterm()
    with pytest.raises(Terminated) as caught:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises at once; the sleep only bounds a failure
    assert isinstance(caught.value, KeyboardInterrupt)  # every Ctrl-C path handles it unchanged
    assert stopped_by(caught.value) == "SIGTERM"
    assert stopped_by(KeyboardInterrupt()) == "SIGTERM"  # ray.wait re-raises a plain one; the cause is kept
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def test_ctrl_c_is_named_ctrl_c(sigterm_restored):
    assert stopped_by(KeyboardInterrupt()) == "Ctrl-C"


def test_forge_handler_is_put_back_after_a_library_replaces_it(sigterm_restored):
    stop_on_sigterm()
    with sigterm_kept():
        _install_foreign_handler()
    assert stops_on_sigterm()


def test_a_handler_that_is_not_forges_is_left_alone(sigterm_restored):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # library use: FORGE never installed its handler
    with sigterm_kept():
        _install_foreign_handler()
    assert not stops_on_sigterm() and signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL


def test_inside_stops_between_steps_the_first_signal_is_noted_and_a_second_stops_at_once(sigterm_restored):
    stop_on_sigterm()
    with stops_between_steps() as request:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # delivered; nothing raised
        assert request.requested and isinstance(request.interrupt(), Terminated)
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # as after FORGE's own handler: the next one kills
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler

    with stops_between_steps() as request:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert request.requested and type(request.interrupt()) is KeyboardInterrupt
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_stops_between_steps_leaves_handlers_it_does_not_own(sigterm_restored):
    import threading

    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # library use: FORGE never installed its SIGTERM handler
    with stops_between_steps() as request:
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL and not request.requested
    seen = []
    worker = threading.Thread(target=lambda: seen.append(stops_between_steps().__enter__().requested))
    worker.start(), worker.join()
    assert seen == [False]  # off the main thread signals cannot be handled: never requested
