"""``agc proto``: encode, decode and list frames of the agc radio protocol (debugging aid).

    agc proto encode SETPOINT --d 1.5 --alpha 0.3 --wp-id 2
    agc proto decode a5 e1 02 00 05 dc 05 b8 0b 02 65 18
    agc proto messages

Field values are SI units (m, rad, 1/s, m/s, m/s^2, s, Hz) as in ``protocol.host``;
enumerations also take their names (``--mode estop``).  Decoding takes hex with or
without spaces (several frames, garbage in between) from the arguments or stdin.
"""

from __future__ import annotations

import re
import sys

import click

from ground.errors import AgcError
from protocol import host
from protocol import messages as m


class FieldValue(click.ParamType):
    """A number (SI units) or, for enumerations, one of the member names."""

    name = "value"

    def __init__(self, words: dict[str, int] | None = None, flags: dict[int, str] | None = None):
        self.words = words or {}
        self.flags = {w: bit for bit, w in (flags or {}).items()}

    def convert(self, value, param, ctx):
        if isinstance(value, (int, float)):
            return value
        text = str(value).strip()
        if text.lower() in self.words:
            return text.lower()
        if self.flags and text and all(w in self.flags for w in re.split(r"[|,+]", text.lower())):
            return sum(self.flags[w] for w in set(re.split(r"[|,+]", text.lower())))
        try:
            return float(text) if any(c in text for c in ".eEnN") else int(text, 0)
        except ValueError:
            names = list(self.words) or list(self.flags)
            hint = f" or one of {', '.join(names)}" if names else ""
            self.fail(f"{value!r} is not a number{hint}", param, ctx)


def _field_help(mid: int, spec: tuple) -> str:
    si, wire_name, unit, exp, lo, hi, ovf = spec
    words = host.ENUMS.get((mid, si))
    flags = host.FLAGS.get((mid, si))
    if unit:
        scale = 10.0 ** exp
        digits = max(0, -exp)
        rng = f"{lo * scale:.{digits}f} .. {hi * scale:.{digits}f} {unit}"
        text = f"{si} in {unit} ({rng}, step {scale:g}; saturates)"
    elif words:
        text = f"{si}: {' | '.join(words)} (or its number)"
    elif flags:
        text = f"{si}: bit flags " + ", ".join(f"{b}={w}" for b, w in flags.items()) \
            + " (a number or names joined by |)"
    else:
        text = f"{si}: integer {lo} .. {hi}" + (" (wraps)" if ovf == m.WRAP else " (saturates)")
    default = host.DEFAULTS[mid].get(si)
    if default is not None:
        text += f"  [default {default}]"
    else:
        text += "  [required]"
    return text


def _encode_command(mid: int) -> click.Command:
    name = m.NAMES[mid]

    def run(seq: int | None, **opts):
        fields = {k: v for k, v in opts.items() if v is not None}
        try:
            frame = host.encode(mid, seq=0 if seq is None else seq, **fields)
        except host.ProtocolError as exc:
            raise AgcError(f"{exc}; see `agc proto encode {name} --help`") from None
        click.echo(frame.hex(" "))
        _warn_changed(mid, fields, frame)

    params: list[click.Parameter] = [click.Option(["--seq"], type=click.IntRange(0, 255), default=None,
                           help="Sequence number 0..255 (default 0).")]
    for spec in host.SI_FIELDS[mid]:
        si = spec[0]
        params.append(click.Option([f"--{si.replace('_', '-')}", si],
                                   type=FieldValue(host.ENUMS.get((mid, si)),
                                                   host.FLAGS.get((mid, si))),
                                   default=None, help=_field_help(mid, spec)))
    return click.Command(name, callback=run,
                         params=params, help=f"Print one {name} frame as hex.",
                         short_help=f"{name} ({len(params) - 1} fields)")


def _warn_changed(mid: int, asked: dict, frame: bytes) -> None:
    """Say on stderr which values the frame carries differently (saturated or wrapped)."""
    [msg] = host.decode(frame)
    for (si, wire_name, unit, exp, lo, hi, ovf), wire in zip(host.SI_FIELDS[mid], msg.values):
        if si not in asked or isinstance(asked[si], str):
            continue
        want = float(asked[si])
        if abs(want - wire * 10.0 ** exp) > 0.5 * 10.0 ** exp + 1e-12:
            how = "wrapped" if ovf == m.WRAP else "saturated"
            click.echo(f"note: {si}={asked[si]:g} is out of range, {how} to "
                       f"{host.format_field(mid, si, wire, unit, exp)}", err=True)


class MessageGroup(click.Group):
    """The message names as subcommands, in any case (`setpoint` = `SETPOINT`)."""

    def get_command(self, ctx, cmd_name):
        return super().get_command(ctx, cmd_name.upper())

    def resolve_command(self, ctx, args):
        if args and args[0].upper() not in self.commands and not args[0].startswith("-"):
            raise AgcError(f"unknown message {args[0]!r}; known: {', '.join(m.IDS)}")
        return super().resolve_command(ctx, args)


@click.group()
def proto() -> None:
    """Encode and decode frames of the agc radio protocol (see protocol/SPEC.md)."""


@proto.group("encode", cls=MessageGroup)
def encode() -> None:
    """Print the frame of MESSAGE with the given field values as hex.

    Example: agc proto encode SETPOINT --d 1.5 --alpha 0.3 --wp-id 2
    """


for _mid in sorted(m.MESSAGES):
    encode.add_command(_encode_command(_mid))


_HEX_OK = re.compile(r"^(0x)?[0-9a-fA-F]*$")


def parse_hex(words: list[str]) -> bytes:
    """Bytes from hex words (spaces, colons, commas, 0x prefixes allowed); AgcError if bad."""
    digits = []
    for i, word in enumerate(words, 1):
        for token in re.split(r"[\s:,]+", word.strip()):
            if not token:
                continue
            if not _HEX_OK.match(token):
                bad = next(c for c in token.removeprefix("0x") if c not in "0123456789abcdefABCDEF")
                raise AgcError(f"not hexadecimal: {token!r} (character {bad!r}) in argument {i}; "
                               "give the bytes as hex, e.g. 'a5 e1 02' or 'a5e102'")
            digits.append(token.removeprefix("0x"))
    text = "".join(digits)
    if len(text) % 2:
        raise AgcError(f"odd number of hex digits ({len(text)}): a byte is two digits; "
                       "check for a missing or extra digit")
    return bytes.fromhex(text)


@proto.command("decode")
@click.argument("hex_words", nargs=-1, metavar="HEX...")
def decode(hex_words: tuple[str, ...]) -> None:
    """Decode frames given as hex (arguments, or stdin when none) and explain rejections.

    Prints one line per decoded message (fields in SI units) and per rejected stretch
    of bytes (why: bad CRC, other protocol version, unknown message, truncated, ...).
    Exit status 0 when every byte belonged to a valid frame, 1 when something was rejected.
    """
    words = list(hex_words) if hex_words else [sys.stdin.read()]
    data = parse_hex(words)
    if not data:
        raise AgcError("no bytes to decode: give hex as arguments or on stdin")
    items = host.decode(data)
    for item in items:
        click.echo(item.text())
    if any(isinstance(i, host.Rejected) for i in items):
        sys.exit(1)


@proto.command("messages")
def messages() -> None:
    """List the messages, their fields (SI names and units), sizes and the fingerprint."""
    click.echo(f"agc protocol {m.PROTOCOL_MAJOR}.{m.PROTOCOL_MINOR}, "
               f"fingerprint 0x{m.FINGERPRINT:08x}")
    for mid in sorted(m.MESSAGES):
        plen = m.payload_len(mid)
        click.echo(f"{m.NAMES[mid]} id={mid} frame={plen + m.OVERHEAD} bytes "
                   f"crc_extra=0x{m.CRC_EXTRA[mid]:02x}")
        for spec in host.SI_FIELDS[mid]:
            click.echo(f"  --{spec[0].replace('_', '-')}: {_field_help(mid, spec)}")
