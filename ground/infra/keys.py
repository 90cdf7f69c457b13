"""Link keys for signed UGV frames: made by ``agc keygen``, read by ``flash``/``sim``/links.

A key file holds 32 random bytes as 64 hex digits and a newline (the format the board's
``keystore.py`` reads as ``sign.key``), written with mode 0600 because whoever has it
can drive the robot.  ``read_key(path)`` returns the bytes or raises one ``ConfigError``
saying what is wrong; ``key_id(key)`` (8 hex digits of its SHA-256) is what records and
messages show instead of the key.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from ground.errors import ConfigError
from protocol.sign import parse_key


def key_id(key: bytes) -> str:
    return hashlib.sha256(key).hexdigest()[:8]


def new_key() -> bytes:
    from protocol import messages as pm

    return os.urandom(pm.KEY_LEN)


def write_key(path: Path, force: bool = False) -> bytes:
    """Write a new key to path (mode 0600); an existing file is kept unless force."""
    key = new_key()
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise ConfigError(f"{path} exists: it may be the key a robot has; pick another file, "
                          "or pass --force to replace it") from None
    except OSError as exc:
        raise ConfigError(f"cannot write the key file {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return key


def read_key(path: Path) -> bytes:
    try:
        text = Path(path).read_text(encoding="ascii")
    except FileNotFoundError:
        raise ConfigError(f"no key file {path}: make one with `agc keygen {path}`") from None
    except OSError as exc:
        raise ConfigError(f"cannot read the key file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path} is not a key file (not ASCII text): make one with `agc keygen`") from None
    try:
        return parse_key(text)
    except ValueError as exc:
        raise ConfigError(f"{path}: {exc}; make a key with `agc keygen`") from None
