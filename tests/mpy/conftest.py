"""pytest on CPython for the modules that also run under MicroPython (tools/mpytest.py).

As on a device, the modules import their helpers (``spec_vectors``, ``mpyskip``) flat from
their own folder, and a test that writes files writes them in the current directory (a
board's flash root, the runner's scratch directory): here each test gets its own
``tmp_path`` as the current directory, so nothing lands in the checkout.
"""

import pathlib
import sys

import pytest

_HERE = str(pathlib.Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)


@pytest.fixture(autouse=True)
def _scratch_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
