"""Where the UGV firmware lives in the repository, and importing its pure modules on CPython.

``firmware_dir()`` is ``firmware/ugv`` of this checkout (an AgcError if it is missing,
e.g. an installed wheel without the firmware); ``load_firmware_module("law")`` imports a
firmware module with the board's flat layout (``import law``) -- the simulator's
dynamics-only mode uses the firmware's own fixed-point law this way, so there is one
implementation of it.  ``protocol_dir()`` is the protocol package copied to the board.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType

from ground.errors import AgcError

_ROOT = Path(__file__).resolve().parents[1]


def repo_root() -> Path:
    return _ROOT


def firmware_dir() -> Path:
    """The firmware folder ``firmware/ugv`` (its files go to the board's root)."""
    d = _ROOT / "firmware" / "ugv"
    if not (d / "app.py").is_file():
        raise AgcError(f"the UGV firmware folder {d} is missing: run agc from a checkout of the "
                       "repository (pip install -e .)")
    return d


def protocol_dir() -> Path:
    d = _ROOT / "protocol"
    if not (d / "codec.py").is_file():
        raise AgcError(f"the protocol package {d} is missing: reinstall agc")
    return d


def firmware_files() -> list[Path]:
    """Every .py file the board needs, firmware and protocol (unix-only files included)."""
    fw = sorted(firmware_dir().rglob("*.py"))
    proto = sorted(p for p in protocol_dir().glob("*.py") if p.name != "host.py")
    return fw + proto


def load_firmware_module(name: str) -> ModuleType:
    """Import firmware module ``name`` (e.g. "law", "config") on CPython."""
    d = str(firmware_dir())
    if d not in sys.path:
        sys.path.append(d)
    root = str(_ROOT)
    if root not in sys.path:
        sys.path.append(root)
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            raise AgcError(f"no firmware module {name!r} in {d}") from None
        raise
