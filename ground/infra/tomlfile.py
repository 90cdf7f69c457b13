"""Reading the TOML files a user hands to agc (scenarios, camera, colours), with one kind
of error for all of them: a ``ConfigError`` that names the file and, for a syntax error,
the line, and says what to do."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from ground.errors import ConfigError


def read_toml(path: str | Path, kind: str, missing_hint: str) -> tuple[dict, str]:
    """The parsed document and its text.  ``kind`` names the file in messages ("camera",
    "colour", "scenario"); ``missing_hint`` says how to get one when it does not exist."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{kind} file {p} not found; {missing_hint}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read {kind} file {p}: {exc}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"line (\d+)", msg)
        where = f", line {m.group(1)}" if m else ""
        raise ConfigError(f"{kind} file {p}{where}: not valid TOML ({msg}); fix the syntax there") from None
