"""Helpers for tests that stop a subprocess with Ctrl-C."""

import signal


def sigint_default() -> None:
    """``preexec_fn`` for a subprocess a test stops with Ctrl-C (SIGINT): give it SIGINT's
    default disposition, as a terminal does.  A test runner started as a background job
    (``cmd &`` in a shell without job control) has SIGINT ignored, every child inherits
    that, and a Python child then never raises KeyboardInterrupt -- the test would
    measure the shell it was started from, not agc."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
