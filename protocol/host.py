"""Ground-side (CPython only) helpers over the codec: SI units in, SI units out.

``encode("SETPOINT", d=1.5, alpha=0.3, wp_id=2)`` returns one frame as bytes;
``decode(data)`` returns, in stream order, a ``Message`` for every valid frame and a
``Rejected`` (reason in words, stream offset, raw bytes) for everything else;
``StreamDecoder`` does the same incrementally for a live link.  These allocate freely;
the board uses ``protocol.codec`` directly.

SI field names are the wire names without their unit suffix (``d_mm`` -> ``d`` in m,
``alpha_e4`` -> ``alpha`` in rad, ``timeout_ms`` -> ``timeout`` in s, ...); the table is
``SI_FIELDS`` and SPEC.md.  Unitless fields (ids, flags, counters, enumerations) keep
their names and are ints; enumerations also accept their names (``mode="estop"``).
"""

import math

from protocol import messages as m
from protocol.codec import Decoder, Encoder

_SUFFIXES = ("_mm_s2", "_mm_s", "_mm", "_e4", "_ms", "_us")


def si_name(wire_name, unit):
    """SI name of a wire field: the unit suffix dropped when the field has a unit."""
    if unit:
        for suf in _SUFFIXES:
            if wire_name.endswith(suf):
                return wire_name[: -len(suf)]
    return wire_name


# msg_id -> tuple of (si name, wire name, unit, exp, lo, hi, overflow)
SI_FIELDS = {
    mid: tuple((si_name(f[0], f[5]), f[0], f[5], f[6], f[2], f[3], f[4]) for f in fields)
    for mid, (_, fields) in m.MESSAGES.items()
}

# msg_id -> {field name: (index, exp)}: SI names take SI values, wire names wire integers.
_BY_NAME = {
    mid: {**{f[0]: (i, f[3]) for i, f in enumerate(spec)}, **{f[1]: (i, 0) for i, f in enumerate(spec)}}
    for mid, spec in SI_FIELDS.items()
}

_STOP_MODES = {"now": m.STOP_NOW, "estop": m.STOP_ESTOP, "release": m.STOP_RELEASE}
_ACK_RESULTS = {"ok": m.ACK_OK, "range": m.ACK_RANGE, "refused": m.ACK_REFUSED}
_ROLES = {"ground": m.ROLE_GROUND, "pico": m.ROLE_PICO, "esp32": m.ROLE_ESP32, "unix": m.ROLE_UNIX}
_STATES = {"idle": m.ST_IDLE, "driving": m.ST_DRIVING, "failsafe": m.ST_FAILSAFE,
           "estop": m.ST_ESTOP, "error": m.ST_ERROR}
_MSG_IDS = {name.lower(): mid for mid, name in m.NAMES.items()}

# (msg_id, field) -> {word: value}: enumerations accept and show names.
ENUMS = {
    (m.STOP, "mode"): _STOP_MODES,
    (m.ACK, "result"): _ACK_RESULTS,
    (m.ACK, "msg_id"): _MSG_IDS,
    (m.HELLO, "role"): _ROLES,
    (m.TELEMETRY, "state"): _STATES,
}

# (msg_id, field) -> {bit value: word}: bit flags shown by name.
FLAGS = {
    (m.SETPOINT, "flags"): {m.SP_PREDICTED: "predicted", m.SP_LAST_WP: "last_wp"},
    (m.HELLO, "status"): {m.HS_REFUSING: "refusing", m.HS_ESTOP: "estop",
                          m.HS_CONFIGURED: "configured", m.HS_KEYED: "keyed"},
    (m.TELEMETRY, "flags"): {m.TF_MISMATCH: "mismatch", m.TF_TIMEOUT: "timeout",
                             m.TF_SATURATED: "saturated", m.TF_REFUSING: "refusing"},
}

# Fields that may be left out of encode() and what they default to; the rest are required.
_TELEM_COUNTERS = ("wp_id", "flags", "rx_ok", "rx_crc", "rx_version", "rx_unknown",
                   "seq_gaps", "loop", "uptime", "rx_badsig", "rx_replay", "rx_unsigned")
DEFAULTS = {
    m.HELLO: {"major": m.PROTOCOL_MAJOR, "minor": m.PROTOCOL_MINOR,
              "fingerprint": m.FINGERPRINT, "sw_major": 0, "sw_minor": 0, "sw_patch": 0,
              "role": m.ROLE_GROUND, "status": 0, "sign_floor_s": 0},
    m.SETPOINT: {"wp_id": 0, "flags": 0},
    m.STOP: {},
    m.CONFIG: {},
    m.ACK: {"field": m.ACK_NO_FIELD},
    m.TELEMETRY: {k: 0 for k in _TELEM_COUNTERS},
}

REASONS = {
    m.C_CRC: "bad CRC (corrupted, or the sender's definition of this message differs)",
    m.C_VERSION: "other protocol version",
    m.C_UNKNOWN: "unknown message",
    m.C_LENGTH: "impossible length for this message",
    m.C_SKIPPED: "not a frame",
    m.C_BADSIG: "bad signature (forged, or signed with another key or link id)",
    m.C_REPLAY: "replayed or out-of-date signed frame (timestamp not newer than the last)",
}


class ProtocolError(ValueError):
    """A message or field the caller named does not exist, or a value is not a number."""


def message_id(msg):
    """The id of a message given by name (any case) or id; ProtocolError when unknown."""
    if isinstance(msg, int) and not isinstance(msg, bool):
        if msg in m.MESSAGES:
            return msg
    elif isinstance(msg, str) and msg.upper() in m.IDS:
        return m.IDS[msg.upper()]
    raise ProtocolError(f"unknown message {msg!r}; known: {', '.join(m.IDS)}")


def to_wire(value, exp):
    """An SI value (float) as the nearest wire integer for scale 10**exp (not yet saturated)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ProtocolError(f"{value!r} is not a number") from None
    if math.isnan(x):
        raise ProtocolError("NaN cannot be sent")
    if math.isinf(x):
        return 1 << 40 if x > 0 else -(1 << 40)  # saturated by the encoder
    return int(round(x / 10.0 ** exp)) if exp else int(round(x))


def from_wire(wire, exp, unit):
    """A wire integer as its SI value: float when the field has a unit, else int."""
    if not unit:
        return wire
    return wire * 10.0 ** exp


def _field_value(mid, si, exp, value):
    table = ENUMS.get((mid, si))
    if table is not None and isinstance(value, str):
        key = value.lower()
        if key in table:
            return table[key]
        if not key.lstrip("-").isdigit():
            raise ProtocolError(f"{m.NAMES[mid]} {si}: {value!r} is not one of {', '.join(table)}")
    return to_wire(value, exp)


def wire_values(msg, **si_fields):
    """(msg_id, wire ints in field order) for SI field values; unknown/missing -> ProtocolError."""
    mid = message_id(msg)
    spec = SI_FIELDS[mid]
    by_name = _BY_NAME[mid]
    values = {}
    for key, value in si_fields.items():
        k = key.replace("-", "_")
        if k not in by_name:
            names = ", ".join(f[0] for f in spec)
            raise ProtocolError(f"{m.NAMES[mid]} has no field {key!r}; its fields: {names}")
        idx, exp = by_name[k]
        if idx in values:
            raise ProtocolError(f"{m.NAMES[mid]} field {spec[idx][0]!r} given twice")
        values[idx] = _field_value(mid, spec[idx][0], exp, value)
    out = []
    for i, (si, wire_name, unit, exp, lo, hi, ovf) in enumerate(spec):
        if i in values:
            out.append(values[i])
        elif si in DEFAULTS[mid]:
            out.append(to_wire(DEFAULTS[mid][si], exp))
        else:
            raise ProtocolError(f"{m.NAMES[mid]} needs field {si!r}"
                                + (f" (in {unit})" if unit else ""))
    return mid, out


_ENCODER = Encoder()


def encode(msg, seq = None, **si_fields):
    """One frame (bytes) of `msg` (name or id) with SI field values; seq=None numbers in turn.

    Out-of-range values are saturated (WRAP fields taken modulo their width), as on the
    board.  Raises ProtocolError for an unknown message or field, a missing field or a
    value that is not a number.
    """
    mid, values = wire_values(msg, **si_fields)
    return encode_wire(mid, values, seq)


def encode_wire(msg_id, values, seq = None):
    """One frame from wire integers (field order); seq=None numbers frames in turn."""
    n = _ENCODER.encode(message_id(msg_id), list(values), -1 if seq is None else seq & 0xFF)
    return bytes(_ENCODER.buf[:n])


class FrameEncoder:
    """SI frames numbered by this encoder's own sequence (use one per link)."""

    def __init__(self, seq = 0):
        self._enc = Encoder()
        self._enc.seq = seq & 0xFF

    @property
    def seq(self):
        """The sequence number the next frame will carry."""
        return self._enc.seq

    def encode(self, msg, **si_fields):
        """One frame of `msg` with SI field values (as ``encode``), numbered in turn."""
        mid, values = wire_values(msg, **si_fields)
        n = self._enc.encode(mid, values)
        return bytes(self._enc.buf[:n])


class Message:
    """A decoded message: name, id, seq, SI ``fields`` (dict), wire ``values``, stream offset."""

    __slots__ = ("name", "msg_id", "seq", "fields", "values", "offset", "raw")

    def __init__(self, name, msg_id, seq, fields, values=(), offset=0, raw=b""):
        self.name = name
        self.msg_id = msg_id
        self.seq = seq
        self.fields = fields
        self.values = tuple(values)
        self.offset = offset
        self.raw = raw

    def __eq__(self, other):
        return isinstance(other, Message) and (self.msg_id, self.seq, self.values) == (
            other.msg_id, other.seq, other.values)

    def __repr__(self):
        return f"Message({self.name}, seq={self.seq}, {self.fields})"

    def text(self):
        """One line: name, seq and every field in SI units with enumerations named."""
        parts = []
        for (si, wire_name, unit, exp, lo, hi, ovf), wire in zip(SI_FIELDS[self.msg_id], self.values):
            parts.append(f"{si}={format_field(self.msg_id, si, wire, unit, exp)}")
        return f"{self.name} seq={self.seq} " + " ".join(parts)


class Rejected:
    """Bytes that are not a valid frame: ``reason`` in words, stream ``offset``, ``raw`` bytes."""

    __slots__ = ("reason", "offset", "raw")

    def __init__(self, reason, offset, raw):
        self.reason = reason
        self.offset = offset
        self.raw = raw

    def __eq__(self, other):
        return isinstance(other, Rejected) and (self.reason, self.offset, self.raw) == (
            other.reason, other.offset, other.raw)

    def __repr__(self):
        return f"Rejected({self.reason!r}, offset={self.offset}, raw={self.raw.hex()})"

    def text(self):
        return f"rejected at byte {self.offset}: {self.reason} [{self.raw.hex(' ')}]"


def format_field(mid, si, wire, unit, exp):
    """A field's SI value as text, with its unit, enumeration name or flag names."""
    enum = ENUMS.get((mid, si))
    if enum is not None:
        for word, v in enum.items():
            if v == wire:
                return word
        return str(wire)
    flags = FLAGS.get((mid, si))
    if flags is not None:
        names = [w for bit, w in flags.items() if wire & bit]
        rest = wire & ~sum(flags)
        if rest:
            names.append(hex(rest))
        return "|".join(names) if names else "0"
    if not unit:
        return str(wire)
    digits = max(0, -exp)
    return f"{wire * 10.0 ** exp:.{digits}f} {unit}"


def _extent(header):
    """Bytes of the frame whose header (5 bytes) this is: signed frames carry SIG_LEN more."""
    return m.OVERHEAD + header[4] + (m.SIG_LEN if header[2] & m.SIGNED else 0)


def _message(dec, offset, raw):
    mid = dec.msg_id
    vals = dec.values[: dec.nfields]
    fields = {s[0]: from_wire(v, s[3], s[2]) for s, v in zip(SI_FIELDS[mid], vals)}
    return Message(m.NAMES[mid], mid, dec.seq, fields, vals, offset, raw)


class StreamDecoder:
    """Incremental decoder for a live link: ``feed(bytes) -> list`` of Message (and
    Rejected when ``report_rejects``); ``counters`` names the codec's counters."""

    def __init__(self, report_rejects = False):
        self.report_rejects = report_rejects
        self._dec = Decoder()
        setattr(self._dec, "on_reject", self._on_reject)  # the codec's hook (None there)
        self._events = []  # (offset, counter)
        self._out = []
        self._tail = bytearray()  # bytes not yet consumed by the codec (for raw slices)
        self._tail_off = 0  # stream offset of _tail[0]
        self._pending_skip = []  # [offset, count] of a run of skipped bytes
        self._covered = 0  # skipped bytes before this offset belong to a reported frame
        self._abs_base = 0

    @property
    def counters(self):
        return dict(zip(m.COUNTER_NAMES, self._dec.counters))

    @property
    def decoder(self):
        return self._dec

    def _base(self):
        """The codec's buffer origin as an absolute stream offset (its own wraps at 2**30)."""
        self._abs_base += (self._dec.base - self._abs_base) & 0x3FFFFFFF
        return self._abs_base

    def _on_reject(self, counter, r):
        self._events.append((self._base() + r, counter))

    def _raw(self, start, n):
        i = start - self._tail_off
        return bytes(self._tail[max(0, i): max(0, i + n)])

    def _flush_skip(self):
        if self._pending_skip:
            off, n = self._pending_skip
            self._pending_skip = []
            if self.report_rejects:
                self._out.append(Rejected(f"{REASONS[m.C_SKIPPED]} ({n} byte{'s' * (n != 1)} skipped)",
                                          off, self._raw(off, n)))

    def _emit_events(self, frames):
        """Turn codec reject events into Rejected items; frames = decoded (offset, length)."""
        for off, c in self._events:
            if c == m.C_SKIPPED:
                if off < self._covered:
                    continue
                if self._pending_skip and self._pending_skip[0] + self._pending_skip[1] == off:
                    self._pending_skip[1] += 1
                else:
                    self._flush_skip()
                    self._pending_skip = [off, 1]
                continue
            self._flush_skip()
            if not self.report_rejects:
                continue
            raw = self._raw(off, 5)
            reason = REASONS[c]
            if c in (m.C_CRC, m.C_LENGTH, m.C_BADSIG, m.C_REPLAY) and len(raw) >= 5:
                ln = _extent(raw)
                raw = self._raw(off, ln)
                self._covered = max(self._covered, off + ln)
                if c == m.C_CRC:
                    name = m.NAMES.get(raw[2] & 0x7F, "?")
                    if any(off < fo < off + ln for fo, _ in frames):
                        reason = f"truncated {name} (cut short by the next frame)"
                    else:
                        reason = (f"bad CRC in a {name} frame (corrupted, or the sender's "
                                  f"definition of {name} differs)")
                elif c == m.C_LENGTH:
                    reason = f"{reason} {m.NAMES.get(raw[2] & 0x7F, '?')} (payload {raw[4]} bytes)"
                else:
                    reason = f"{reason}: {m.NAMES.get(raw[2] & 0x7F, '?')}"
            elif c in (m.C_VERSION, m.C_UNKNOWN) and len(raw) >= 5:
                # Every major keeps the 5-byte header, so the frame's extent is known.
                raw = self._raw(off, _extent(raw))
                self._covered = max(self._covered, off + len(raw))
            if c == m.C_VERSION:
                v = raw[1] if len(raw) > 1 else 0
                reason = f"{reason} (major {v & 0x0F}, this side speaks {m.PROTOCOL_MAJOR})"
            elif c == m.C_UNKNOWN:
                reason = f"{reason} id {raw[2] if len(raw) > 2 else '?'}"
            self._out.append(Rejected(reason, off, raw))
        self._events = []

    def feed(self, data):
        """Decode what `data` completes; returns Messages (and Rejected if reporting)."""
        dec = self._dec
        self._tail += data
        view = memoryview(bytes(data))
        pos = 0
        found = []
        while True:
            if pos < len(view):
                pos += dec.feed(view[pos:pos + 128])
            got = False
            while True:
                mid = dec.poll()
                if mid < 0:
                    break
                got = True
                ln = dec.frame_len
                off = self._base() + dec._r - ln
                found.append((off, ln, _message(dec, off, self._raw(off, ln))))
            if pos >= len(view) and not got:
                break
        frames = [(o, n) for o, n, _ in found]
        self._emit_events(frames)
        self._flush_skip()
        # Interleave messages and rejections by stream offset.
        rejected = self._out
        self._out = []
        items = [(o, 1, msg) for o, _, msg in found] + [(r.offset, 0, r) for r in rejected]
        items.sort(key=lambda t: (t[0], t[1]))
        out = [it for _, _, it in items if self.report_rejects or isinstance(it, Message)]
        # Forget consumed bytes except what the codec still holds.
        keep_from = self._base() + dec._r
        if self._pending_skip:
            keep_from = min(keep_from, self._pending_skip[0])
        drop = keep_from - self._tail_off
        if drop > 0:
            del self._tail[:drop]
            self._tail_off = keep_from
        return out

    def finish(self):
        """At the end of a stream: what is left, reported as truncated or skipped."""
        dec = self._dec
        out = []
        while dec._r < dec._w:
            start = self._base() + dec._r
            rest = bytes(dec.buf[dec._r:dec._w])
            if self.report_rejects:
                self._flush_skip()
                out.extend(self._out)
                self._out = []
                if len(rest) >= 5 and rest[2] & 0x7F in m.NAMES:
                    want = _extent(rest)
                    reason = f"truncated {m.NAMES[rest[2] & 0x7F]} ({len(rest)} of {want} bytes)"
                else:
                    reason = f"truncated frame ({len(rest)} bytes)"
                out.append(Rejected(reason, start, rest))
            self._covered = max(self._covered, start + len(rest))
            dec._r += 1  # give up on this frame start; look for frames inside it
            out.extend(self.feed(b""))
        self._flush_skip()
        out.extend(self._out)
        self._out = []
        dec.reset()
        return out


def decode(data):
    """Every Message and Rejected in `data`, in stream order (a partial last frame is
    reported as truncated)."""
    sd = StreamDecoder(report_rejects=True)
    return sd.feed(bytes(data)) + sd.finish()
