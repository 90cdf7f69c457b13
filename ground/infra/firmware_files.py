"""Where the UGV firmware lives (checkout or installed package), and importing its pure
modules on CPython.

``firmware_dir()`` is ``firmware/ugv`` of this checkout, or, in an installed agc (``pip
install .``, ``pipx install .``: no checkout), the copy that ``setup.py`` ships inside
the package as ``ground/_firmware/ugv``; ``load_firmware_module("law")`` imports a
firmware module with the board's flat layout (``import law``) -- the simulator's
dynamics-only mode uses the firmware's own fixed-point law this way, so there is one
implementation of it.  ``protocol_dir()`` is the protocol package copied to the board.
"""

from __future__ import annotations

import importlib
import shutil
import sys
from pathlib import Path
from types import ModuleType

from ground.errors import AgcError

_ROOT = Path(__file__).resolve().parents[2]
# Where setup.py puts the firmware in a wheel (ground/_firmware/ugv).
_PACKAGED = Path(__file__).resolve().parents[1] / "_firmware" / "ugv"


def repo_root() -> Path:
    """The folder holding ``protocol/`` (the checkout, or site-packages when installed)."""
    return _ROOT


def firmware_dir() -> Path:
    """The firmware folder (its files go to the board's root): the checkout's
    ``firmware/ugv`` when agc runs from one, else the copy shipped in the package."""
    for d in (_ROOT / "firmware" / "ugv", _PACKAGED):
        if (d / "app.py").is_file():
            return d
    raise AgcError(f"the UGV firmware is missing (neither {_ROOT / 'firmware' / 'ugv'} nor "
                   f"{_PACKAGED}): reinstall agc (pip install .) or run it from a checkout")


def protocol_dir() -> Path:
    d = _ROOT / "protocol"
    if not (d / "codec.py").is_file():
        raise AgcError(f"the protocol package {d} is missing: reinstall agc")
    return d


def firmware_files() -> list[Path]:
    """Every MicroPython source: the board's files plus the unix board's entry point."""
    return [src for src, _ in board_files()] + [firmware_dir() / name for name in HOST_ONLY]


# Host-only firmware files, never copied to a board: the unix board's entry point and
# its pty UART and recording fakes (a real board has machine.UART / PWM / Pin).
HOST_ONLY = ("unix_main.py", "unixhw.py")
PROTOCOL_HOST_ONLY = ("host.py", "vectors.py")  # CPython-side helpers of the protocol package


def board_files() -> list[tuple[Path, str]]:
    """(source, path on the board) of every file ``agc flash`` copies: the firmware at the
    board's root (``boards/`` as a package), the protocol as the ``protocol`` package."""
    fw = firmware_dir()
    out = [(p, p.relative_to(fw).as_posix()) for p in sorted(fw.rglob("*.py"))
           if p.name not in HOST_ONLY and "__pycache__" not in p.parts]
    pd = protocol_dir()
    out += [(p, "protocol/" + p.name) for p in sorted(pd.glob("*.py")) if p.name not in PROTOCOL_HOST_ONLY]
    return out


def load_firmware_module(name: str) -> ModuleType:
    """Import firmware module ``name`` (e.g. "law", "config", "boards.unix") on CPython.

    The firmware imports its modules flat, as on the board (``import config``), so in
    this process they are top-level modules.  Its folder therefore goes first on
    sys.path, and every firmware name already imported is checked to come from that
    folder: a same-named module from elsewhere (a ``config`` or ``app`` package in the
    environment) would otherwise be run as firmware without a word.
    """
    fw = firmware_dir()
    d = str(fw)
    if d not in sys.path:
        sys.path.insert(0, d)
    root = str(_ROOT)
    if root not in sys.path:
        sys.path.append(root)
    try:
        mod = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            raise AgcError(f"no firmware module {name!r} in {d}") from None
        raise
    for own in _firmware_names(fw):
        other = sys.modules.get(own)
        origin = getattr(other, "__file__", None) if other is not None else None
        if other is not None and (origin is None or not Path(origin).resolve().is_relative_to(fw)):
            raise AgcError(f"the module {own!r} loaded from {origin or 'a built-in'} shadows the "
                           f"firmware's {own}.py in {d}: run agc in an environment without a "
                           f"top-level {own!r} module")
    return mod


def _firmware_names(fw: Path) -> list[str]:
    return [p.stem for p in fw.glob("*.py")] + [p.name for p in fw.iterdir() if (p / "__init__.py").is_file()]


def tool_command(name: str, module: str | None = None) -> str | None:
    """The path of a command-line tool installed with agc (``micropython``, ``mpy-cross``).

    Looked up first next to this interpreter (``sys.executable``'s bin folder: the
    virtual environment agc runs from, activated or not), then, for ``module``, inside
    that Python package (``mpy_cross`` ships its binary there), then on PATH.  None
    when none of them has it.
    """
    here = Path(sys.executable).parent / name
    if here.is_file():
        return str(here)
    if module is not None:
        try:
            mod = importlib.import_module(module)
        except ImportError:
            mod = None
        exe = getattr(mod, name.replace("-", "_"), None) if mod is not None else None
        if isinstance(exe, str) and Path(exe).is_file():
            return exe
    return shutil.which(name)
