"""The message set of agc's radio protocol: ids, field layouts, enumerations, schema hashes.

This module is the single definition both sides build from (CPython ground station and
MicroPython firmware).  Everything derived from it -- payload lengths, per-message
``CRC_EXTRA`` schema bytes, the message-set ``FINGERPRINT`` -- is computed here at import
time from the definitions below, so two programs whose definitions differ disagree on
those numbers and reject each other's frames (see ``protocol/SPEC.md``).

A field is ``(name, wire type, lo, hi, overflow, unit, exp)``:

* wire type: ``T_U8``, ``T_I8``, ``T_U16``, ``T_I16`` (little endian), ``T_U30`` (4 bytes
  little endian, top two bits reserved = 0 so the value is a small int on every
  MicroPython port), ``T_U4`` (low nibble of a new byte), ``T_U4H`` (high nibble of the
  byte the preceding ``T_U4`` field started);
* ``lo``..``hi``: the integer range on the wire;
* overflow: ``SAT`` (an out-of-range value is clamped to lo/hi, never wrapped) or ``WRAP``
  (counters and ids: taken modulo ``hi + 1``, which is a power of two);
* unit and ``exp``: the SI value is ``wire * 10**exp`` in ``unit`` ("" = a plain integer).

Messages are added or extended only by appending (minor version); anything else is a new
major version.  No dataclasses, enum or typing: this file runs on MicroPython.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

PROTOCOL_MAJOR = const(1)
PROTOCOL_MINOR = const(1)  # 1.1: signed frames, HELLO.sign_floor_s, TELEMETRY's auth counters

# Frame layout (see SPEC.md): SYNC, VER, ID, SEQ, LEN, payload[LEN], CRC lo, CRC hi.
SYNC = const(0xA5)
# The version byte carries the major in its low nibble and the complement in its high
# nibble, so a random byte after a SYNC looks like "another version" only 15 times in 256.
VERSION_BYTE = const(((~PROTOCOL_MAJOR & 0x0F) << 4) | PROTOCOL_MAJOR)  # major 1: 0xE1
HEADER_LEN = const(5)
CRC_LEN = const(2)
OVERHEAD = const(7)
MAX_PAYLOAD = const(64)  # longest payload accepted (room for newer minors' appended fields)
MAX_FRAME = const(84)  # OVERHEAD + MAX_PAYLOAD + SIG_LEN (a signed frame)

# Signed frames (SPEC section 6): bit 7 of the ID byte set, and between the payload and
# the CRC a 13-byte trailer, as in MAVLink 2: link id (1), timestamp (6, little endian,
# 10 us units since 2015-01-01 UTC, strictly increasing per link) and the first 6 bytes
# of HMAC-SHA256(key, VER .. timestamp).  The CRC covers the trailer too.
SIGNED = const(0x80)
SIG_LEN = const(13)
TAG_LEN = const(6)
N_LINKS = const(8)  # link ids 0..7; each keeps its own timestamp high-water mark
TS_PER_S = const(100000)  # timestamp units per second (10 us)
KEY_LEN = const(32)  # bytes of a link key (agc keygen)

# HELLO is frozen across majors (as MAVLink freezes HEARTBEAT): in every major its ID is
# 1, its base fields are the ones below and its CRC_EXTRA is this, so a receiver proves a
# HELLO of another major with the full CRC before it acts on it.  A test pins both.
HELLO_FROZEN_EXTRA = const(0x82)
HELLO_FROZEN_LEN = const(11)

# Wire types.
T_U8 = const(0)
T_I8 = const(1)
T_U16 = const(2)
T_I16 = const(3)
T_U30 = const(4)
T_U4 = const(5)
T_U4H = const(6)
TYPE_NAMES = ("u8", "i8", "u16", "i16", "u30", "u4", "u4h")
TYPE_SIZE = (1, 1, 2, 2, 4, 1, 0)

SAT = const(0)
WRAP = const(1)

# Message ids.
HELLO = const(1)
SETPOINT = const(2)
STOP = const(3)
CONFIG = const(4)
ACK = const(5)
TELEMETRY = const(6)
MAX_ID = const(6)

# Enumerations and bit flags.
STOP_NOW = const(0)  # stop the wheels, drive again on the next SETPOINT
STOP_ESTOP = const(1)  # stop and latch: SETPOINTs are ignored until STOP_RELEASE
STOP_RELEASE = const(2)  # clear the emergency-stop latch (the wheels stay stopped)

ACK_OK = const(0)  # every field applied
ACK_RANGE = const(1)  # field `field` out of the board's accepted range: nothing applied
ACK_REFUSED = const(2)  # the board refuses (e-stop latched, mismatch): nothing applied
ACK_NO_FIELD = const(255)

ROLE_GROUND = const(0)
ROLE_PICO = const(1)
ROLE_ESP32 = const(2)
ROLE_UNIX = const(3)

HS_REFUSING = const(1)  # the board refuses to drive: protocol mismatch with its peer
HS_ESTOP = const(2)  # the emergency stop is latched
HS_CONFIGURED = const(4)  # a CONFIG has been applied since boot
HS_KEYED = const(8)  # a link key is installed: motion and CONFIG only from signed frames

SP_PREDICTED = const(1)  # d, alpha are a prediction (markers not seen in this frame)
SP_LAST_WP = const(2)  # the waypoint is the last one of the mission

ST_IDLE = const(0)
ST_DRIVING = const(1)
ST_FAILSAFE = const(2)  # link timeout: wheels stopped until a fresh SETPOINT
ST_ESTOP = const(3)
ST_ERROR = const(4)

TF_MISMATCH = const(1)  # frames of another protocol version or message set were received
TF_TIMEOUT = const(2)  # the link timeout has expired at least once since the last TELEMETRY
TF_SATURATED = const(4)  # the last wheel command was saturated (curvature kept)
TF_REFUSING = const(8)  # the board refuses to drive (see HS_REFUSING)

# Decoder counters (indexes into Decoder.counters).
C_OK = const(0)  # frames accepted
C_CRC = const(1)  # candidate frames whose CRC (incl. CRC_EXTRA) did not match
C_VERSION = const(2)  # frames of another protocol major version
C_UNKNOWN = const(3)  # frames with an unknown message id
C_LENGTH = const(4)  # frames whose length is impossible for their message id
C_SEQ_GAP = const(5)  # frames missing according to the sequence numbers
C_SKIPPED = const(6)  # bytes dropped while hunting for a frame start
C_OVERRUN = const(7)  # bytes dropped because feed() found the receive buffer full
C_BADSIG = const(8)  # signed frames whose tag (or link id) is wrong: forged or wrong key
C_REPLAY = const(9)  # authentic signed frames whose timestamp is not newer: replayed or old
N_COUNTERS = const(10)
COUNTER_NAMES = ("ok", "crc", "version", "unknown", "length", "seq_gap", "skipped", "overrun",
                 "badsig", "replay")

_CONFIG_FIELDS = (
    ("k_e4", T_U16, 0, 65535, SAT, "1/s", -4),
    ("l_mm", T_U16, 0, 65535, SAT, "m", -3),
    ("vmax_mm_s", T_U16, 0, 65535, SAT, "m/s", -3),
    ("accel_mm_s2", T_U16, 0, 65535, SAT, "m/s^2", -3),
    ("timeout_ms", T_U16, 0, 65535, SAT, "s", -3),
    ("telem_hz", T_U8, 0, 255, SAT, "Hz", 0),
)

# id -> (name, fields).  Field order is the order of the wire integers in `values`.
MESSAGES = {
    HELLO: ("HELLO", (
        ("major", T_U8, 0, 255, SAT, "", 0),
        ("minor", T_U8, 0, 255, SAT, "", 0),
        ("fingerprint", T_U30, 0, 0x3FFFFFFF, SAT, "", 0),
        ("sw_major", T_U8, 0, 255, SAT, "", 0),
        ("sw_minor", T_U8, 0, 255, SAT, "", 0),
        ("sw_patch", T_U8, 0, 255, SAT, "", 0),
        ("role", T_U8, 0, 255, SAT, "", 0),
        ("status", T_U8, 0, 255, WRAP, "", 0),
        # 1.1: the board accepts signed frames only with timestamps after this (s since 2015)
        ("sign_floor_s", T_U30, 0, 0x3FFFFFFF, SAT, "", 0),
    )),
    SETPOINT: ("SETPOINT", (
        ("d_mm", T_U16, 0, 65535, SAT, "m", -3),
        ("alpha_e4", T_I16, -31416, 31416, SAT, "rad", -4),
        ("wp_id", T_U4, 0, 15, WRAP, "", 0),
        ("flags", T_U4H, 0, 15, WRAP, "", 0),
    )),
    STOP: ("STOP", (
        ("mode", T_U8, 0, 255, SAT, "", 0),
    )),
    CONFIG: ("CONFIG", _CONFIG_FIELDS),
    ACK: ("ACK", (
        ("msg_id", T_U8, 0, 255, SAT, "", 0),
        ("result", T_U8, 0, 255, SAT, "", 0),
        ("field", T_U8, 0, 255, SAT, "", 0),
    ) + _CONFIG_FIELDS),
    TELEMETRY: ("TELEMETRY", (
        ("state", T_U8, 0, 255, SAT, "", 0),
        ("flags", T_U8, 0, 255, WRAP, "", 0),
        ("wp_id", T_U8, 0, 255, WRAP, "", 0),
        ("left_mm_s", T_I16, -32768, 32767, SAT, "m/s", -3),
        ("right_mm_s", T_I16, -32768, 32767, SAT, "m/s", -3),
        ("rx_ok", T_U16, 0, 65535, WRAP, "", 0),
        ("rx_crc", T_U16, 0, 65535, WRAP, "", 0),
        ("rx_version", T_U16, 0, 65535, WRAP, "", 0),
        ("rx_unknown", T_U16, 0, 65535, WRAP, "", 0),
        ("seq_gaps", T_U16, 0, 65535, WRAP, "", 0),
        ("loop_us", T_U16, 0, 65535, SAT, "s", -6),
        ("uptime_ms", T_U30, 0, 0x3FFFFFFF, WRAP, "s", -3),
        # 1.1: signed-link counters of the board (all modulo 65536)
        ("rx_badsig", T_U16, 0, 65535, WRAP, "", 0),
        ("rx_replay", T_U16, 0, 65535, WRAP, "", 0),
        ("rx_unsigned", T_U16, 0, 65535, WRAP, "", 0),
    )),
}

# Fields added by a later minor version are listed here as (msg_id, first extension index);
# they are appended after the base fields and are not covered by CRC_EXTRA (SPEC.md).
EXTENSIONS = {HELLO: 8, TELEMETRY: 12}

MAX_FIELDS = const(15)


def crc16_update(crc, data, start=0, end=-1):
    """CRC-16/MCRF4XX (MAVLink's X.25 accumulate) of data[start:end] continued from crc.

    Bitwise reference version for import-time hashing; the codec uses a table.
    """
    if end < 0:
        end = len(data)
    i = start
    while i < end:
        t = (data[i] ^ crc) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
        i += 1
    return crc


def _field_text(f):
    return "%s:%s:%d:%d:%d:%s:%d" % (f[0], TYPE_NAMES[f[1]], f[2], f[3], f[4], f[5], f[6])


def schema_text(msg_id):
    """The canonical text of one message's base definition (what CRC_EXTRA hashes)."""
    name, fields = MESSAGES[msg_id]
    nbase = EXTENSIONS.get(msg_id, len(fields))
    parts = [name, str(msg_id)]
    for f in fields[:nbase]:
        parts.append(_field_text(f))
    return " ".join(parts)


def _extra(msg_id):
    c = crc16_update(0xFFFF, schema_text(msg_id).encode())
    return (c & 0xFF) ^ (c >> 8)


def _fingerprint():
    # FNV-1a (32 bit) over the major and every message's full definition, folded to 30
    # bits so it travels as T_U30 and stays a small int on 32-bit boards.
    h = 0x811C9DC5
    text = "agc %d|" % PROTOCOL_MAJOR
    for mid in sorted(MESSAGES):
        fields = MESSAGES[mid][1]
        text += schema_text(mid) + "|"
        for f in fields[EXTENSIONS.get(mid, len(fields)):]:
            text += _field_text(f) + ";"
    for b in text.encode():
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return (h ^ (h >> 30)) & 0x3FFFFFFF


def payload_len(msg_id, nfields=-1):
    """Bytes taken by the first nfields fields (all when -1) of a message's payload."""
    fields = MESSAGES[msg_id][1]
    if nfields < 0:
        nfields = len(fields)
    n = 0
    for f in fields[:nfields]:
        n += TYPE_SIZE[f[1]]
    return n


CRC_EXTRA = {}
for _mid in MESSAGES:
    CRC_EXTRA[_mid] = _extra(_mid)
FINGERPRINT = _fingerprint()

NAMES = {}
IDS = {}
for _mid in MESSAGES:
    NAMES[_mid] = MESSAGES[_mid][0]
    IDS[MESSAGES[_mid][0]] = _mid


def field_names(msg_id):
    """Field names of a message, in wire order."""
    return tuple(f[0] for f in MESSAGES[msg_id][1])
