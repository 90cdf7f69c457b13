"""Coverage-guided fuzzing of the parsers that take files and MAVLink (maintainers' tool).

Usage::

    python3 tools/fuzz.py list
    python3 tools/fuzz.py TARGET [--runs N] [--max-len BYTES] [--seconds S]
    python3 tools/fuzz.py all --runs 200000

Each target is a function of one ``bytes`` input that feeds it to one parser the way the
outside world does (a file a user hands over, a vehicle's MAVLink).  The radio's frame
decoders have their own structure-aware fuzzer, ``agc bench fuzz`` (millions of hostile
byte streams into the firmware's and the ground's decoders and the firmware's App).  The parser may accept the
input or reject it with the project's one clear error (an ``AgcError``: a single line
that says what is wrong); anything else -- another exception, a multi-line or empty
message, a non-finite sample kept from a vehicle -- is a crash.  The fuzzer is atheris (libFuzzer for CPython; ``pip install atheris``): it
instruments the project's modules and grows its corpus from the seed files of
``tests/fuzz/corpus/TARGET/``; a crash is written as ``crash-*`` in the current folder
and should be added to that corpus once fixed.  ``tests/fuzz/test_corpus.py`` replays
every corpus file through the same targets on every test run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "tests" / "fuzz" / "corpus"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


class Crash(AssertionError):
    """A target's input made a parser misbehave (see the module docstring)."""


def _clear_error(exc: BaseException) -> None:
    from ground.errors import AgcError

    if not isinstance(exc, AgcError):
        raise exc
    msg = str(exc)
    if not msg.strip() or "\n" in msg.strip() or "Traceback" in msg:
        raise Crash(f"not one clear line: {msg!r}") from exc


_TMP = tempfile.mkdtemp(prefix="agc-fuzz-")


def _as_file(data: bytes, name: str) -> Path:
    p = Path(_TMP) / name
    p.write_bytes(data)
    return p


# ---------------------------------------------------------------------------- targets
def _file_target(loader: str, name: str):
    """A target that hands the input to ``loader`` ("module:function") as the file ``name``."""
    def target(data: bytes) -> None:
        import importlib

        module, func = loader.split(":")
        try:
            getattr(importlib.import_module(module), func)(_as_file(data, name))
        except BaseException as exc:  # noqa: BLE001 - judged by _clear_error
            _clear_error(exc)

    target.__doc__ = f"{name} read by {loader.replace(':', '.')}."
    return target


# target name -> (the parser a user's file goes to, the name the input is written under)
FILE_TARGETS = {
    "scenario": ("ground.sim.scenario:load_scenario", "scenario.toml"),
    "session": ("ground.mission.settings:load_session_settings", "session.toml"),
    "camera": ("ground.core.camera:load_camera", "camera.toml"),
    "colors": ("ground.vision.colors:load_colors", "colors.toml"),
    "waypoints-csv": ("ground.mission.waypoints:load_route", "route.csv"),
    "waypoints-wpl": ("ground.mission.waypoints:load_route", "mission.waypoints"),
    "waypoints-plan": ("ground.mission.waypoints:load_route", "mission.plan"),
    "campaign": ("ground.sim.campaign:load_campaign", "campaign.toml"),
}


_MAV: dict = {}


def _mavlink_link():
    """One MavlinkUavLink, made once, against the project's simulated vehicle on a
    loopback socket (its handshake is real); the inputs then arrive as that vehicle."""
    if not _MAV:
        from ground.links.mavlink import MavlinkUavLink
        from ground.sim.mavlink_vehicle import MavlinkVehicle, VehicleClock
        from ground.sim.quad import Quadcopter

        veh = MavlinkVehicle(Quadcopter(), "udpin:127.0.0.1:0", "ardupilot")
        clock = VehicleClock(veh)
        link = MavlinkUavLink(veh.gcs_address, clock=clock, request_streams=False)
        clock.link = link
        _MAV.update(vehicle=veh, link=link, clock=clock, sysid=veh.sysid)
    return _MAV


_MAV_KINDS = ("HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
              "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS", "EKF_STATUS_REPORT",
              "ESTIMATOR_STATUS", "GPS_RAW_INT", "HOME_POSITION", "COMMAND_ACK", "STATUSTEXT",
              "PARAM_VALUE", "AUTOPILOT_VERSION", "TIMESYNC", "MOUNT_ORIENTATION",
              "GIMBAL_DEVICE_ATTITUDE_STATUS")


def _mav_frames(data: bytes, sysid: int) -> bytes:
    """Well-framed MAVLink 2 packets (right length, CRC and CRC_EXTRA) whose payloads are
    the fuzzer's bytes: NaN and infinite floats, bad enums, unterminated strings -- what a
    misbehaving vehicle can send that the parser will pass on.  Raw bytes are mixed in."""
    from pymavlink.dialects.v20 import ardupilotmega as m

    out = bytearray()
    i, seq = 0, 0
    while i + 2 <= len(data):
        sel = data[i]
        i += 1
        if sel & 0x80:  # raw noise of the next few bytes
            n = 1 + (sel & 0x0F)
            out += data[i:i + n]
            i += n
            continue
        name = _MAV_KINDS[sel % len(_MAV_KINDS)]
        cls = getattr(m, "MAVLink_" + name.lower() + "_message")
        n = cls.lengths and sum(cls.lengths) and struct_size(cls)
        payload = bytes(data[i:i + n]).ljust(n, b"\0")
        i += n
        msgid = cls.id
        src = sysid if data[i - 1:i] != b"\xff" else 42  # now and then another vehicle
        hdr = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, src, 1,
                     msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
        crc = m.x25crc(hdr[1:] + payload)
        crc.accumulate(bytes([cls.crc_extra]))
        out += hdr + payload + bytes([crc.crc & 0xFF, crc.crc >> 8])
        seq += 1
    return bytes(out)


def struct_size(cls) -> int:
    import struct

    return struct.calcsize(cls.unpacker.format)


def target_mavlink(data: bytes) -> None:
    """A misbehaving vehicle: MAVLink messages with any payload reach MavlinkUavLink.
    It may ignore them or end in one clear LinkError; what it keeps (attitude, position)
    must be finite, since the session de-rotates and commands with it."""
    import math

    from pymavlink.dialects.v20 import ardupilotmega as m

    h = _mavlink_link()
    link = h["link"]
    parser = m.MAVLink(None)
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(_mav_frames(data, h["sysid"])) or []
        now = h["clock"].now()
        for msg in msgs:
            link._handle(msg, now)
    except BaseException as exc:  # noqa: BLE001
        _clear_error(exc)
    a, p = link.latest_attitude, link.latest_position
    for sample in (a, p):
        if sample is not None and not all(math.isfinite(v) for v in vars(sample).values()
                                          if isinstance(v, float)):
            raise Crash(f"the link kept a non-finite sample from the vehicle: {sample}")


TARGETS = dict(sorted({**{n: _file_target(*v) for n, v in FILE_TARGETS.items()},
                       "mavlink": target_mavlink}.items()))


def corpus_files(target: str) -> list[Path]:
    d = CORPUS / target
    return sorted(p for p in d.iterdir() if p.is_file()) if d.is_dir() else []


# ---------------------------------------------------------------------------- driver
def _fuzz_one(target: str, runs: int, max_len: int, seconds: int) -> int:
    """Fuzz one target in this process with atheris; return libFuzzer's exit status."""
    import atheris

    with atheris.instrument_imports(include=["ground", "pymavlink"]):
        import ground.core.camera  # noqa: F401
        import ground.mission.settings  # noqa: F401
        import ground.mission.waypoints  # noqa: F401
        import ground.sim.campaign  # noqa: F401
        import ground.sim.scenario  # noqa: F401
        import ground.vision.colors  # noqa: F401
        import ground.links.mavlink  # noqa: F401
    fn = TARGETS[target]
    work = Path(tempfile.mkdtemp(prefix=f"agc-fuzz-{target}-"))
    seeds = CORPUS / target
    args = [sys.argv[0], f"-atheris_runs={runs}", f"-max_len={max_len}", "-print_final_stats=1"]
    if seeds.is_dir():
        args += [str(work), str(seeds)]
    if seconds:
        args.append(f"-max_total_time={seconds}")
    atheris.Setup(args, fn)
    atheris.Fuzz()
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("target", help="a target name, 'all' or 'list'")
    ap.add_argument("--runs", type=int, default=100_000, help="inputs per target")
    ap.add_argument("--max-len", type=int, default=4096, help="longest input, bytes")
    ap.add_argument("--seconds", type=int, default=0, help="stop a target after this long (0: no limit)")
    a = ap.parse_args(argv)
    if a.target == "list":
        for name, fn in TARGETS.items():
            print(f"{name:<18} {(fn.__doc__ or '').strip().splitlines()[0] if fn.__doc__ else ''}")
        return 0
    if a.target == "all":
        import subprocess

        worst = 0
        for name in TARGETS:
            t0 = time.monotonic()
            print(f"== {name}", flush=True)
            rc = subprocess.call([sys.executable, __file__, name, "--runs", str(a.runs),
                                  "--max-len", str(a.max_len), "--seconds", str(a.seconds)])
            print(f"== {name}: exit {rc} in {time.monotonic() - t0:.0f} s", flush=True)
            worst = worst or rc
        return worst
    if a.target not in TARGETS:
        print(f"unknown target {a.target!r}: one of {', '.join(TARGETS)}", file=sys.stderr)
        return 2
    os.environ.setdefault("AGC_FUZZ", "1")
    return _fuzz_one(a.target, a.runs, a.max_len, a.seconds)


if __name__ == "__main__":
    sys.exit(main())
