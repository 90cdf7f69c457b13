"""Faults injected into a simulated session, and the outside judge of what they did.

A ``Fault`` names one disturbance of the kind a field team meets, in the session's
simulated time (s):

============  ==========================================================================
kind          what happens between ``at_s`` and ``at_s + duration_s`` (inf = for good)
============  ==========================================================================
none          nothing: the reference run of the same seed
dropout       the radio carries nothing, either way (``direction``: up, down, both)
corrupt       each byte is replaced by another with probability ``rate`` (per byte)
duplicate     each ground frame is sent twice with probability ``rate``
delay         every ground frame arrives ``delay_s`` late (in order)
reorder       with probability ``rate`` a ground frame is held back behind the next one
occlusion     both markers are hidden from the UAV's camera (something in the way)
freeze        the video link delivers no frame (a stalled stream)
kill          the ground process dies at ``at_s`` (SIGKILL: no orderly stop, nothing
              more on the radio, the record left as the disk has it)
uav_silent    the UAV's MAVLink link carries nothing from the vehicle (heartbeat loss)
gps_loss      the vehicle loses its GPS fix (GPS_RAW_INT fix 0, EKF without position)
============  ==========================================================================

The UAV faults act on the simulated MAVLink vehicle (``ground.sim.mavlink_vehicle``):
their runs fly the UAV through ``MavlinkUavLink`` over a loopback socket.

``RadioFaults`` sits between the session's ``UgvLink`` and the board: it wraps the link's
``_write`` (one call = one ground frame) and ``_read``.  Before it alters anything it
hands every frame the ground wrote to the ``Judge``: the ground's own bytes are the
truth of what was commanded.

``Judge`` decides from outside the firmware -- the genuine frames and the board's wheel
outputs, never the firmware's counters -- whether the UGV ever moved on a wrong command:
with no slew limit (``accel_mm_s2 = 0``, which the campaign requires) the board's wheel
speeds after any accepted SETPOINT are exactly the fixed-point law of that SETPOINT's d
and alpha (``firmware/ugv/law.py``, imported, not copied) under the latest genuine CONFIG.
An output that moves the wheels and equals the law of no SETPOINT the ground sent is a
*wrong motion*: the board acted on bytes the ground never sent.  Outputs that equal the
law of an old genuine SETPOINT are *stale*: their age (send time of the newest matching
SETPOINT to the output's time) is reported as ``stale_motion_ms_max``; with the 100 ms
link timeout it stays near the timeout unless a frame was delayed in flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ground.errors import ConfigError
from ground.infra.firmware_files import load_firmware_module
from protocol import messages as pm
from protocol.codec import Decoder

RADIO_KINDS = ("dropout", "corrupt", "duplicate", "delay", "reorder")
VIDEO_KINDS = ("occlusion", "freeze")
UAV_KINDS = ("uav_silent", "gps_loss")
KINDS = ("none",) + RADIO_KINDS + VIDEO_KINDS + ("kill",) + UAV_KINDS
DIRECTIONS = ("up", "down", "both")


@dataclass(frozen=True)
class Fault:
    """One injected fault (see the module docstring); times in s of session time."""

    kind: str = "none"
    at_s: float = 10.0
    duration_s: float = 1.0
    rate: float = 0.0
    delay_s: float = 0.0
    direction: str = "both"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown fault kind {self.kind!r}: use one of {', '.join(KINDS)}")
        if self.direction not in DIRECTIONS:
            raise ConfigError(f"fault direction {self.direction!r}: use one of {', '.join(DIRECTIONS)}")
        if not self.at_s >= 0 or not self.duration_s > 0:
            raise ConfigError(f"fault {self.kind}: at_s must be >= 0 and duration_s > 0 "
                              f"(got {self.at_s}, {self.duration_s}); 'inf' means for good")
        if not 0.0 <= self.rate <= 1.0:
            raise ConfigError(f"fault {self.kind}: rate must be within 0..1 (got {self.rate})")
        if self.kind in ("corrupt", "duplicate", "reorder") and self.rate <= 0:
            raise ConfigError(f"fault {self.kind} needs a rate > 0 (per byte or per frame)")
        if self.kind == "delay" and not self.delay_s > 0:
            raise ConfigError("fault delay needs delay_s > 0")

    @property
    def end_s(self) -> float:
        return self.at_s + self.duration_s

    def active(self, t: float) -> bool:
        return self.at_s <= t < self.end_s

    @property
    def expects_stop(self) -> bool:
        """Whether the wheels must come to rest because of this fault: the radio or the
        ground station is gone past the board's link timeout, or the UGV cannot be seen
        (the session stops it).  Corruption, duplicates, delay and reordering cost
        frames, not the link: the UGV may drive on through them; so may a UAV that lost
        its GPS while the session servos it by vision."""
        return self.kind in ("dropout", "kill", "occlusion", "freeze", "uav_silent")

    @property
    def radio(self) -> bool:
        return self.kind in RADIO_KINDS

    @property
    def video(self) -> bool:
        return self.kind in VIDEO_KINDS

    @property
    def uav(self) -> bool:
        return self.kind in UAV_KINDS

    def apply_to_vehicle(self, vehicle: Any, t: float) -> None:
        """Set the simulated MAVLink vehicle's state for session time ``t``."""
        on = self.active(t)
        if self.kind == "uav_silent":
            vehicle.muted = on
        elif self.kind == "gps_loss":
            vehicle.gps = not on

    def describe(self) -> str:
        span = "for good" if math.isinf(self.duration_s) else f"{self.duration_s:g} s"
        extra = ""
        if self.kind == "corrupt":
            extra = f" at {self.rate:g}/byte"
        elif self.kind in ("duplicate", "reorder"):
            extra = f" at {self.rate:g}/frame"
        elif self.kind == "delay":
            extra = f" by {1000 * self.delay_s:g} ms"
        if self.kind == "none":
            return "no fault"
        if self.kind == "kill":
            return f"ground process killed at {self.at_s:g} s"
        where = f" ({self.direction})" if self.kind in ("dropout", "corrupt") else ""
        return f"{self.kind}{extra}{where} at {self.at_s:g} s, {span}"


def _corrupt(data: bytes, rate: float, rng: np.random.Generator) -> bytes:
    """Each byte replaced by a different one with probability ``rate``."""
    if not data:
        return data
    hit = rng.random(len(data)) < rate
    if not hit.any():
        return data
    b = bytearray(data)
    for i in np.flatnonzero(hit):
        b[i] ^= int(rng.integers(1, 256))
    return bytes(b)


class RadioFaults:
    """The radio between the session's ``UgvLink`` and the board, with ``fault`` in it.

    ``now()`` gives the session time; ``judge`` sees every frame the ground wrote, before
    any fault touches it.  ``release(t)`` (called by the rig before each board step)
    delivers the frames held back by ``delay`` and ``reorder``.
    """

    def __init__(self, fault: Fault, seed: int, now: Callable[[], float], judge: "Judge"):
        self.fault = fault
        self.rng = np.random.default_rng(seed + 7919)
        self.now = now
        self.judge = judge
        self._write: Callable[[bytes], None] | None = None
        self._held: list[tuple[float, bytes]] = []  # (release time, frame), in order
        self._behind: bytes | None = None  # reorder: the frame waiting for the next one
        self.frames_dropped = 0
        self.frames_altered = 0
        self.dead = False  # the ground process was killed: nothing reaches the radio
        self.last_intact_t = -math.inf  # session time of the last frame delivered as sent

    def wrap(self, link: Any) -> None:
        """Put this radio into ``link`` (its ``_write`` and ``_read``)."""
        self._write = link._write
        read = link._read
        link._write = self.uplink
        link._read = lambda: self.downlink(read())

    def _on(self, t: float, direction: str) -> bool:
        # Only a radio fault touches the radio: the others (and "none", whose window
        # is the dataclass default) must pass every frame as sent.
        f = self.fault
        return f.radio and f.active(t) and (f.direction == "both" or f.direction == direction)

    def uplink(self, data: bytes) -> None:
        if self.dead:
            return
        t = self.now()
        self.judge.sent(t, data)
        f = self.fault
        if not self._on(t, "up"):
            self._flush_behind()
            self._write(data)
            self.last_intact_t = t
            return
        if f.kind == "dropout":
            self.frames_dropped += 1
        elif f.kind == "corrupt":
            out = _corrupt(data, f.rate, self.rng)
            self.frames_altered += out != data
            self._write(out)
        elif f.kind == "duplicate":
            self._write(data)
            if self.rng.random() < f.rate:
                self.frames_altered += 1
                self._write(data)
        elif f.kind == "delay":
            self._held.append((t + f.delay_s, data))
            self.release(t)
        elif f.kind == "reorder":
            if self._behind is not None:
                self._write(data)
                self._flush_behind()
            elif self.rng.random() < f.rate:
                self.frames_altered += 1
                self._behind = data
            else:
                self._write(data)

    def _flush_behind(self) -> None:
        if self._behind is not None:
            b, self._behind = self._behind, None
            self._write(b)

    def release(self, t: float) -> None:
        while self._held and self._held[0][0] <= t + 1e-9:
            self._write(self._held.pop(0)[1])

    def downlink(self, data: bytes) -> bytes:
        if not data or not self._on(self.now(), "down"):
            return data
        f = self.fault
        if f.kind == "dropout":
            return b""
        if f.kind == "corrupt":
            return _corrupt(data, f.rate, self.rng)
        return data


class Judge:
    """Wrong and stale motion, and time to stop, judged from outside (module docstring).

    ``firmware_config``: the board's settings at boot (its own keys, as the rig passes
    them); genuine CONFIG frames update the copy the law is evaluated with.
    """

    def __init__(self, firmware_config: dict[str, Any]):
        cfg_mod = load_firmware_module("config")
        self._cfg_mod = cfg_mod
        self._law = load_firmware_module("law")
        self.cfg = cfg_mod.merged(dict(firmware_config))
        if self.cfg.get("accel_mm_s2", 0):
            raise ConfigError("the fault campaign judges wheel outputs against the law exactly: "
                              "run it with no slew limit (firmware accel_mm_s2 = 0)")
        self._dec = Decoder()
        # (l, r) -> send time of the newest genuine SETPOINT with that law output
        self._targets: dict[tuple[int, int], float] = {}
        self.wrong_motion: list[dict[str, Any]] = []
        self.stale_ms_max = 0.0
        self.outputs: list[tuple[float, int, int, int]] = []  # (t, left, right, state)
        self.last_sent_t = -math.inf
        self.setpoints_sent = 0

    def sent(self, t: float, data: bytes) -> None:
        self.last_sent_t = t
        dec = self._dec
        dec.feed(data, len(data))
        mid = dec.poll()
        while mid >= 0:
            v = dec.values
            if mid == pm.SETPOINT:
                c = self.cfg
                self.setpoints_sent += 1
                lr = self._law.wheel_speeds(v[0], v[1], c["k_e4"], c["l_mm"], c["track_mm"],
                                            c["vmax_mm_s"])
                self._targets[(int(lr[0]), int(lr[1]))] = t
            elif mid == pm.CONFIG:
                cfg = dict(self.cfg)
                if self._cfg_mod.check_wire(v) < 0:
                    self._cfg_mod.apply_wire(cfg, v)
                    self.cfg = cfg
            mid = dec.poll()

    def output(self, t: float, left: int, right: int, state: int) -> None:
        """One wheel output of the board at session time ``t`` (mm/s)."""
        self.outputs.append((t, left, right, state))
        if left == 0 and right == 0:
            return
        sent_at = self._targets.get((left, right))
        if sent_at is None:
            self.wrong_motion.append({"t": t, "left_mm_s": left, "right_mm_s": right})
            return
        self.stale_ms_max = max(self.stale_ms_max, 1000.0 * (t - sent_at))

    def stopped_after(self, t0: float) -> float | None:
        """First output time >= t0 with both wheels at 0 that stays so until the next
        motion, or None if the wheels never stopped after t0."""
        for t, left, right, _ in self.outputs:
            if t >= t0 - 1e-9 and left == 0 and right == 0:
                return t
        return None

    def moving_at(self, t0: float) -> bool:
        """Whether the last output at or before ``t0`` moved the wheels."""
        last = None
        for o in self.outputs:
            if o[0] > t0 + 1e-9:
                break
            last = o
        return last is not None and (last[1] != 0 or last[2] != 0)


@dataclass
class Outcome:
    """What one faulted run did (one row of the campaign's table)."""

    name: str
    fault: str
    seed: int
    wrong_motion_events: int
    stale_motion_ms_max: float
    fault_to_stop_ms: float | None
    moving_at_fault: bool
    outcome: str  # recovered | stopped cleanly | stopped by failsafe | not stopped | failed
    reason: str
    waypoints_reached: int
    waypoints_total: int
    record_complete: bool
    record_messages: int
    wall_s: float
    extra: dict[str, Any] = field(default_factory=dict)
