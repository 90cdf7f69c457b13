"""``agc flash``: copy the UGV firmware to a MicroPython board with mpremote and check it answers.

Steps: probe the board's REPL (MicroPython version and platform) and refuse a board
that is too old, of another kind than ``--board`` or has no MicroPython; stage the
firmware (``firmware/ugv`` at the board's root, the ``protocol`` package, with ``--mpy``
everything but ``main.py`` compiled by ``mpy-cross`` for the board's architecture:
armv6m for the RP2040, xtensawin for the ESP32) and ``config.json`` (the ``--config``
overrides, range-checked here with the firmware's own ``config`` module); copy it with
``mpremote fs cp -r STAGE/. :.``; delete stale ``.py``/``.mpy`` twins; reset; import the
copy on the board and decode the HELLO it would send; print both sides' versions; reset
again so the firmware runs.  ``--board unix`` targets the MicroPython unix port over a
pty (what the tests do): no reset there.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import click

from ground import __version__
from ground.errors import AgcError, ConfigError, LinkError, ProtocolMismatch
from ground.infra.firmware_files import board_files, load_firmware_module, tool_command

BOARDS = {
    # board -> (sys.platform on the board, mpy-cross architecture)
    "pico": ("rp2", "armv6m"),
    "esp32": ("esp32", "xtensawin"),
    "unix": ("linux", "x64"),
}
PLATFORM_BOARD = {v[0]: k for k, v in BOARDS.items()}
MPREMOTE_TIMEOUT_S = 120.0
PROBE_TIMEOUT_S = 10.0  # a MicroPython REPL answers within a second or two, even running main.py


def _is_url(port: str) -> bool:
    return "://" in port


def mpremote(port: str, *args: str, timeout: float = MPREMOTE_TIMEOUT_S) -> str:
    """Run ``mpremote connect PORT resume ARGS...``; its stdout, or a LinkError with its complaint."""
    cmd = [sys.executable, "-m", "mpremote", "connect", port, "resume", *args]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise LinkError(f"mpremote got no answer from {port} within {timeout:g} s: is a MicroPython "
                        "board on that port (and no other program using it)?") from None
    if r.returncode != 0:
        why = (r.stderr.strip() or r.stdout.strip() or "no output").splitlines()[-1]
        if "raw repl" in why.lower() or "could not enter" in why.lower():
            raise LinkError(f"no MicroPython REPL answers on {port} ({why}): install MicroPython on the "
                            "board first (https://micropython.org/download/) or pick the right --port")
        if "failed to access" in why.lower() or "no device" in why.lower():
            raise LinkError(f"cannot open {port} ({why}): is the board plugged in, and the port not in use?")
        raise LinkError(f"mpremote failed on {port}: {why}")
    return r.stdout


PROBE = ("import sys\nv = sys.implementation.version\n"
         "print('AGC-PROBE', sys.platform, '%d.%d.%d' % (v[0], v[1], v[2]), getattr(sys.implementation, '_mpy', 0))")


def probe(port: str) -> tuple[str, tuple[int, int, int], int]:
    try:
        out = mpremote(port, "exec", PROBE, timeout=PROBE_TIMEOUT_S)
    except LinkError as exc:
        if "no answer" not in str(exc):
            raise
        raise LinkError(f"no MicroPython REPL answered on {port} within {PROBE_TIMEOUT_S:g} s: install "
                        "MicroPython on the board (https://micropython.org/download/), check --port, and "
                        "close other programs using the port") from None
    for line in out.splitlines():
        if line.startswith("AGC-PROBE "):
            _, platform, ver, mpy = line.split()
            return platform, tuple(int(x) for x in ver.split(".")), int(mpy)
    raise LinkError(f"the device on {port} answered, but not like MicroPython ({out.strip()[:120]!r}): "
                    "install MicroPython on the board first")


def _vtext(v) -> str:
    return ".".join(str(x) for x in v)


def load_config_file(path: Path | None) -> dict:
    if path is None:
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read the firmware config {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not valid JSON (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path} line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must hold one JSON object of firmware settings")
    try:
        load_firmware_module("config").merged(data)
    except ValueError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return data


def stage(dest: Path, arch: str | None, config: dict, key: bytes | None = None) -> list[str]:
    """Write the board's file tree into dest (compiled for arch when given); the board paths.

    ``key``: the link key, written as the board's ``sign.key`` (64 hex digits)."""
    exe = None
    if arch is not None:
        exe = tool_command("mpy-cross", "mpy_cross")
        if exe is None:
            raise AgcError("--mpy needs the mpy-cross command: pip install mpy-cross")
    written = []
    for src, rel in board_files():
        out = dest / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        if exe is not None and rel != "main.py":
            out = out.with_suffix(".mpy")
            r = subprocess.run([exe, f"-march={arch}", "-o", str(out), str(src)], capture_output=True, text=True)
            if r.returncode != 0:
                raise AgcError(f"mpy-cross failed on {src}: {r.stderr.strip()}")
        else:
            shutil.copyfile(src, out)
        written.append(out.relative_to(dest).as_posix())
    (dest / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    written.append("config.json")
    if key is not None:
        (dest / "sign.key").write_text(key.hex() + "\n")
        written.append("sign.key")
    return written


def cleanup_script(written: list[str]) -> str:
    """Board script removing the .py/.mpy twin of every copied module (a stale .py shadows an .mpy)."""
    twins = []
    for rel in written:
        if rel.endswith(".mpy"):
            twins.append(rel[:-4] + ".py")
        elif rel.endswith(".py") and rel != "main.py":
            twins.append(rel[:-3] + ".mpy")
    return ("import os\nfor p in %r:\n    try:\n        os.remove(p)\n    except OSError:\n        pass\n"
            "print('AGC-CLEAN')" % (twins,))


def wait_for_port(port: str, timeout: float) -> None:
    if _is_url(port):
        time.sleep(1.0)
        return
    deadline = time.monotonic() + timeout
    time.sleep(0.5)  # USB re-enumeration: the port disappears first
    while not os.path.exists(port):
        if time.monotonic() > deadline:
            raise LinkError(f"{port} did not come back within {timeout:g} s after the reset")
        time.sleep(0.2)
    time.sleep(0.5)


def reset(port: str) -> None:
    """Hard-reset the board; the USB port vanishing under mpremote is expected, not an error
    (whether the board came back is checked by the next step)."""
    try:
        mpremote(port, "reset", timeout=30.0)
    except LinkError:
        pass


def identify(port: str) -> dict:
    from protocol import host

    out = mpremote(port, "exec", "import identify\nidentify.main()", timeout=30.0)
    for line in out.splitlines():
        if line.startswith("AGC-HELLO "):
            _, hexs, platform, ver = line.split()
            msgs = [m for m in host.decode(bytes.fromhex(hexs)) if getattr(m, "name", None) == "HELLO"]
            if not msgs:
                raise ProtocolMismatch(f"the board's HELLO {hexs} does not decode with this ground station's "
                                       "protocol: flash again, or update agc on this computer")
            return {"hello": msgs[0].fields, "platform": platform, "micropython": ver}
    raise LinkError(f"the firmware copied to {port} did not start: {out.strip()[-300:]!r}")


def identify_with_retries(port: str, attempts: int) -> dict:
    """``identify``, retried while a freshly reset board's USB port settles."""
    for i in range(attempts):
        try:
            return identify(port)
        except LinkError:
            if i == attempts - 1:
                raise
            time.sleep(1.0)
    raise AssertionError("unreachable")


def run_flash(port: str, board: str | None, mpy: bool, config_path: Path | None, echo=click.echo,
              key_path: Path | None = None) -> dict:
    from ground.infra.keys import key_id, read_key
    from protocol import messages as pm

    version = load_firmware_module("version")
    config = load_config_file(config_path)
    key = read_key(key_path) if key_path is not None else None
    if key is not None and "baud" not in config:
        config["baud"] = 19200  # a signed SETPOINT stream does not fit 9600 Bd at 50 Hz (SPEC 5)
    if not _is_url(port) and not os.path.exists(port):
        raise LinkError(f"serial port {port} does not exist: plug the board in and pass its port "
                        "(e.g. /dev/ttyACM0; `mpremote devs` lists them)")
    platform, mp_version, mpy_abi = probe(port)
    detected = PLATFORM_BOARD.get(platform)
    if board is None:
        board = detected or "pico"
    if detected != board:
        raise AgcError(f"the board on {port} runs MicroPython for {platform!r}, not a {board} "
                       f"({BOARDS[board][0]!r}): pass --board {detected}" if detected else
                       f"the board on {port} is a {platform!r} MicroPython board; agc supports "
                       f"{', '.join(BOARDS)}")
    need = tuple(version.MICROPYTHON_MIN)
    if mp_version < need:
        raise AgcError(f"the board on {port} runs MicroPython {_vtext(mp_version)}; the firmware needs "
                       f"{_vtext(need)} or newer: update MicroPython on the board (https://micropython.org/download/)")
    arch = BOARDS[board][1] if mpy else None
    if mpy and (mpy_abi & 0xFF) != 6:
        raise AgcError(f"the board on {port} loads .mpy version {mpy_abi & 0xFF}, mpy-cross writes 6: "
                       "flash without --mpy, or update MicroPython on the board")
    echo(f"board on {port}: {board}, MicroPython {_vtext(mp_version)}")
    with tempfile.TemporaryDirectory(prefix="agc-flash-") as tmp:
        written = stage(Path(tmp), arch, config, key)
        echo(f"copying {len(written)} files" + (f" (compiled for {arch})" if arch else "")
             + (f", link key {key_id(key)}, UART at {config['baud']} Bd" if key is not None else ""))
        mpremote(port, "fs", "cp", "-r", tmp + "/.", ":.")
    out = mpremote(port, "exec", cleanup_script(written), timeout=30.0)
    if "AGC-CLEAN" not in out:
        raise LinkError(f"could not tidy the board's files: {out.strip()[-200:]!r}")
    if board != "unix":
        reset(port)
        wait_for_port(port, 20.0)
    info = identify_with_retries(port, 1 if board == "unix" else 4)
    h = info["hello"]
    board_proto = (int(h["major"]), int(h["minor"]))
    if board_proto[0] != pm.PROTOCOL_MAJOR or int(h["fingerprint"]) != pm.FINGERPRINT:
        raise ProtocolMismatch(f"the board speaks protocol {board_proto[0]}.{board_proto[1]} (fingerprint "
                               f"{int(h['fingerprint'])}), this ground station {pm.PROTOCOL_MAJOR}."
                               f"{pm.PROTOCOL_MINOR} ({pm.FINGERPRINT}): flash again from this checkout")
    if board != "unix":
        reset(port)  # identify interrupted main.py: run the firmware again
    fw_version = f"{int(h['sw_major'])}.{int(h['sw_minor'])}.{int(h['sw_patch'])}"
    echo(f"board:  agc firmware {fw_version}, protocol {board_proto[0]}.{board_proto[1]} "
         f"(fingerprint {int(h['fingerprint'])}), MicroPython {info['micropython']} on {info['platform']}")
    echo(f"ground: agc {__version__}, protocol {pm.PROTOCOL_MAJOR}.{pm.PROTOCOL_MINOR} "
         f"(fingerprint {pm.FINGERPRINT})")
    if key is not None and not int(h["status"]) & pm.HS_KEYED:
        raise AgcError(f"the board on {port} did not load its link key (its HELLO says no key): "
                       "flash again; if it persists, its flash may be full")
    return {"board": board, "files": written, "firmware_version": fw_version, "hello": h}


@click.command("flash")
@click.option("--port", required=True, help="The board's USB serial port (e.g. /dev/ttyACM0) or a pyserial URL "
              "such as rfc2217://host:port.")
@click.option("--board", type=click.Choice(sorted(BOARDS)), default=None,
              help="Board kind (default: detected from the board; pico = Raspberry Pi Pico / RP2040, "
              "esp32 = ESP32 DevKit, unix = the MicroPython unix port for tests).")
@click.option("--mpy", is_flag=True, help="Compile the firmware with mpy-cross for the board's architecture "
              "(armv6m for the RP2040, xtensawin for the ESP32): faster import, less RAM.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="JSON object of firmware settings (keys of firmware/ugv/config.py) written to the "
              "board's config.json; without it the board uses the defaults.")
@click.option("--key", "key_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Link key file (from `agc keygen`) to install as the board's sign.key: the board "
              "then obeys motion only from frames signed with it; its UART defaults to 19200 Bd.")
def flash(port: str, board: str | None, mpy: bool, config_path: Path | None, key_path: Path | None) -> None:
    """Copy the UGV firmware to a MicroPython board over mpremote and check it answers."""
    run_flash(port, board, mpy, config_path, key_path=key_path)
