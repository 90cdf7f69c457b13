"""The firmware modules the simulator reuses on CPython (``law``, ``config``).

``firmware_module(name)`` goes through ``ground.firmware_files.load_firmware_module``
(the firmware helper's loader) and, while that is not available, loads
``firmware/ugv/<name>.py`` of this repository directly: the same file either way, so
the simulator never carries its own copy of the law or of the config ranges.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from ground.errors import AgcError

_REPO_FW = Path(__file__).resolve().parents[2] / "firmware" / "ugv"


def firmware_module(name: str):
    """The firmware module ``name`` (e.g. "law", "config") imported on CPython."""
    try:
        from ground.firmware_files import load_firmware_module
    except ImportError:
        load_firmware_module = None
    if load_firmware_module is not None:
        return load_firmware_module(name)
    if name in sys.modules and getattr(sys.modules[name], "__file__", "").startswith(str(_REPO_FW)):
        return sys.modules[name]
    path = _REPO_FW / f"{name}.py"
    if not path.is_file():
        raise AgcError(f"firmware module {name!r} not found at {path}: agc needs the "
                       "repository's firmware/ugv folder (reinstall agc from its source tree)")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[name] = mod
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod
