"""Skipping a test of tests/mpy on the interpreters where it cannot apply, with the reason.

``skip(reason)`` raises ``pytest.skip`` on CPython and ``SkipTest`` on MicroPython, where
``tools/mpytest.py`` reports it as ``SKIP file::test: reason`` and counts it apart from
passes and failures.  A skip states what the port lacks (e.g. no native emitter), never
that a behaviour is wrong.
"""


class SkipTest(Exception):
    pass


def skip(reason):
    try:
        import pytest
    except ImportError:  # MicroPython: tools/mpytest.py knows SkipTest by its name
        raise SkipTest(reason)
    pytest.skip(reason)
