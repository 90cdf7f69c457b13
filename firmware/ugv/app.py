"""The UGV main loop, one ``tick(now_ms)`` at a time: link in, safety, law, motors, link out.

``App(cfg, role, uart, left, right, wdt=None)`` receives its hardware (a UART-like
object with ``readinto(buf)`` -> n or None and ``write(buf)``; two ``motor.Motor``; an
optional watchdog with ``feed()``).  Each ``tick``:

1. reads whatever the UART holds into a preallocated buffer and feeds the protocol
   ``Decoder``; handles every complete message (SETPOINT, STOP, CONFIG, HELLO) that the
   signing policy lets through (below);
2. advances the safety state machine: the failsafe stops the wheels at most
   ``timeout_ms`` after the last byte of the last SETPOINT was on the wire (a frame read
   at this tick is taken to have arrived right after the previous read, the earliest it
   can have, and the failsafe fires one tick plus ``safety.MARGIN_MS`` early);
3. runs the fixed-point law (``law.Law``) and the slew limit while driving, else stops;
4. sets both motors (duty = wheel speed / full-duty speed, 1e-4 units);
5. sends TELEMETRY at ``telem_hz``; HELLO answers a HELLO, ACK answers STOP / CONFIG;
6. feeds the watchdog only when all of the above completed and the state is not ERROR.

Signing (``auth``, a ``protocol.sign.Auth`` when the board has a link key; SPEC section
6): the decoder verifies every signed frame (forged -> ``C_BADSIG``, replayed or older
-> ``C_REPLAY``); SETPOINT, CONFIG, ``STOP_RELEASE`` and a HELLO that would lift the
refusal to drive are obeyed only signed; unsigned ``STOP_NOW`` / ``STOP_ESTOP`` are
obeyed (they only ever stop the robot) and every HELLO is answered.  Frames dropped by
this policy are counted in ``unsigned``.  Without a key, signed frames cannot be proven
and are dropped (``C_BADSIG``) except HELLO, which is answered.  ``persist(ts)`` is
called with ``auth.reserved()`` whenever the reserved window moved (about once a minute
while driven signed).

Steady-state ticks allocate nothing (tests/mpy), signed frames included: the tag is
verified by the viper HMAC-SHA256 of ``protocol/hmac256.py`` (``agc bench signing``
measures it; on a port without the native emitter ``protocol.sign`` falls back to
``hashlib``, which allocates).  Message ids, field order and
enumerations come from ``protocol.messages``; no wire format is restated here.
"""

from protocol import messages as pm
from protocol.codec import Decoder, Encoder

import config
import law
import safety
import version

_C_OK = pm.C_OK
_C_CRC = pm.C_CRC
_C_VERSION = pm.C_VERSION
_C_UNKNOWN = pm.C_UNKNOWN
_C_SEQ_GAP = pm.C_SEQ_GAP


def hello_values(out, role, status):
    """Fill out[0:8] with this firmware's HELLO fields (protocol and software versions)."""
    out[0] = pm.PROTOCOL_MAJOR
    out[1] = pm.PROTOCOL_MINOR
    out[2] = pm.FINGERPRINT
    out[3] = version.SW_VERSION[0]
    out[4] = version.SW_VERSION[1]
    out[5] = version.SW_VERSION[2]
    out[6] = role
    out[7] = status
    out[8] = 0  # sign_floor_s: set by App.send_hello when the board has a key


class App:
    """The firmware's state and its tick (see the module docstring)."""

    def __init__(self, cfg, role, uart, left, right, wdt=None, error=None, auth=None, persist=None):
        self.cfg = cfg
        self.role = role
        self.uart = uart
        self.left = left
        self.right = right
        self.wdt = wdt
        self.rx = bytearray(64)
        self.dec = Decoder()
        self.auth = auth
        setattr(self.dec, "auth", auth)
        self.persist = persist
        self.unsigned = 0  # frames dropped by the signing policy (wraps at 2**30)
        self.enc = Encoder()
        mv = memoryview(self.enc.buf)
        self.views = [mv[:n] for n in range(len(self.enc.buf) + 1)]  # write(buf[:n]) w/o alloc
        self.out = [0] * pm.MAX_FIELDS
        self.law = law.Law()
        self.slew = law.Slew()
        self.safety = safety.Safety()
        self.d_mm = 0
        self.alpha_e4 = 0
        self.wp_id = 0
        self.left_mm_s = 0
        self.right_mm_s = 0
        self.left_duty = 0  # signed duty, 1e-4 of full scale, as commanded (before inversion)
        self.right_duty = 0
        self.loop_us = 0  # set by the runner (0 in lockstep: keeps runs reproducible)
        self.t0_ms = -1
        self.now_ms = 0
        self.read_ms = 0  # when the UART was last read
        self.arrived_ms = 0  # the earliest the bytes of this tick's read can have arrived
        self.next_telem_ms = 0
        self.configured = False
        self.seen_version = 0
        self.seen_timeouts = 0
        self.peer_major = -1
        self.error = error  # a boot-time problem (bad config.json): refuse to drive
        self.keepalive = None  # runner.keep_alive's timer once the loop was interrupted
        self._apply(cfg)
        left.stop()
        right.stop()
        if error is not None:
            self.safety.fault()

    # -- configuration ----------------------------------------------------------------
    def _apply(self, cfg):
        self.law.configure(cfg["k_e4"], cfg["l_mm"], cfg["track_mm"], cfg["vmax_mm_s"])
        self.safety.timeout_ms = cfg["timeout_ms"]
        self.safety.lead_ms = cfg["tick_ms"] + safety.MARGIN_MS
        a = cfg["accel_mm_s2"]
        self.step_mm_s = (a * cfg["tick_ms"] + 999) // 1000 if a else 0
        hz = cfg["telem_hz"]
        self.telem_ms = 1000 // hz if hz else 0
        self.full_mm_s = config.full_duty_mm_s(cfg)

    # -- one tick ---------------------------------------------------------------------
    def tick(self, now_ms):
        """Run one control period at time now_ms (ms, wrapping like time.ticks_ms)."""
        if self.t0_ms < 0:
            self.t0_ms = now_ms
            self.next_telem_ms = now_ms
            self.read_ms = now_ms
        self.now_ms = now_ms
        try:
            self._receive()
            self._control()
            self._report()
        except Exception:  # noqa: BLE001 - any failure of the loop is a fault: stop
            self.fail()
            return
        if self.wdt is not None and self.safety.state != safety.ERROR:
            self.wdt.feed()

    def fail(self):
        """Stop the motors and enter ERROR; the watchdog is no longer fed."""
        self.safety.fault()
        self.left_mm_s = self.right_mm_s = 0
        self.left_duty = self.right_duty = 0
        self.left.stop()
        self.right.stop()

    def _receive(self):
        self.arrived_ms = self.read_ms  # these bytes reached the UART after the last read
        self.read_ms = self.now_ms
        n = self.uart.readinto(self.rx)
        if n:
            self.dec.feed(self.rx, n)
        mid = self.dec.poll()
        while mid >= 0:
            self._handle(mid)
            mid = self.dec.poll()
        a = self.auth
        if a is not None and a.dirty:
            a.dirty = False
            if self.persist is not None:
                self.persist(a.reserved())

    def _trusted(self):
        """The last frame may change state: signed (and verified) with a key, unsigned without."""
        return self.dec.signed == (self.auth is not None)

    def _handle(self, mid):
        if mid == pm.HELLO:
            self._hello()
            return
        if not self._trusted() and (mid != pm.STOP or self.dec.values[0] == pm.STOP_RELEASE):
            # STOP_NOW / STOP_ESTOP are obeyed from any frame with a right CRC: they only
            # ever stop the robot.  Everything else needs the policy's trust.
            if self.auth is None:  # a signed frame this board cannot prove
                c = self.dec.counters
                c[pm.C_BADSIG] = (c[pm.C_BADSIG] + 1) & 0x3FFFFFFF
            else:
                self.unsigned = (self.unsigned + 1) & 0x3FFFFFFF
            return
        if mid == pm.SETPOINT:
            self._setpoint()
        elif mid == pm.STOP:
            self._stop()
        elif mid == pm.CONFIG:
            self._config()

    def _hello(self):
        # Every HELLO is answered.  Its major: the VER byte's, or (ours) the field's.
        m = self.dec.major
        if m == pm.PROTOCOL_MAJOR:
            m = self.dec.values[0]
        self.peer_major = m
        if m != pm.PROTOCOL_MAJOR or self._trusted():
            self.safety.hello(m)  # refusing is safe from any HELLO; lifting it needs trust
        elif self.auth is not None:
            self.unsigned = (self.unsigned + 1) & 0x3FFFFFFF
        self.send_hello()

    def _setpoint(self):
        if self.safety.setpoint(self.arrived_ms):
            v = self.dec.values
            self.d_mm = v[0]
            self.alpha_e4 = v[1]
            self.wp_id = v[2]

    def _stop(self):
        ok = self.safety.stop(self.dec.values[0])
        if ok:
            self._halt()
        self._ack(pm.STOP, pm.ACK_OK if ok else pm.ACK_RANGE, pm.ACK_NO_FIELD if ok else 0)

    def _config(self):
        v = self.dec.values
        s = self.safety.state
        if self.safety.refusing or s == safety.ERROR or s == safety.ESTOP:
            self._ack(pm.CONFIG, pm.ACK_REFUSED, pm.ACK_NO_FIELD)
            return
        bad = config.check_wire(v)
        if bad >= 0:
            self._ack(pm.CONFIG, pm.ACK_RANGE, bad)
            return
        config.apply_wire(self.cfg, v)
        self._apply(self.cfg)
        self.configured = True
        self._ack(pm.CONFIG, pm.ACK_OK, pm.ACK_NO_FIELD)

    def _halt(self):
        self.slew.reset()
        self.left_mm_s = self.right_mm_s = 0

    def _control(self):
        s = self.safety
        s.tick(self.now_ms)
        if s.drive_ok():
            lw = self.law
            lw.compute(self.d_mm, self.alpha_e4)
            self.slew.update(lw.left, lw.right, self.step_mm_s)
            self.left_mm_s = self.slew.left
            self.right_mm_s = self.slew.right
        else:
            self._halt()  # stopping is never slew-limited
        self.left_duty = self._duty(self.left_mm_s)
        self.right_duty = self._duty(self.right_mm_s)
        self._drive(self.left, self.left_duty)
        self._drive(self.right, self.right_duty)

    def _duty(self, v):
        d = v * 10000 // self.full_mm_s if v >= 0 else -((-v * 10000) // self.full_mm_s)
        if d > 10000:
            return 10000
        if d < -10000:
            return -10000
        return d

    def _drive(self, m, duty):
        if duty:
            m.set(duty)
        else:
            m.stop()

    # -- frames out -------------------------------------------------------------------
    def _send(self, mid):
        n = self.enc.encode(mid, self.out)
        self.uart.write(self.views[n])

    def _ack(self, mid, result, field):
        o = self.out
        o[0] = mid
        o[1] = result
        o[2] = field
        config.wire_values(self.cfg, o, 3)
        self._send(pm.ACK)

    def status(self):
        """HELLO status bits (HS_*)."""
        s = 0
        if self.safety.refusing:
            s |= pm.HS_REFUSING
        if self.safety.state == safety.ESTOP:
            s |= pm.HS_ESTOP
        if self.configured:
            s |= pm.HS_CONFIGURED
        if self.auth is not None:
            s |= pm.HS_KEYED
        return s

    def send_hello(self):
        hello_values(self.out, self.role, self.status())
        if self.auth is not None:
            self.out[8] = self.auth.floor_s()
        self._send(pm.HELLO)

    def _report(self):
        if not self.telem_ms or safety.diff(self.now_ms, self.next_telem_ms) < 0:
            return
        self.next_telem_ms += self.telem_ms
        if safety.diff(self.now_ms, self.next_telem_ms) >= 0:  # fell behind: do not burst
            self.next_telem_ms = self.now_ms + self.telem_ms
        self.send_telemetry()

    def flags(self):
        """TELEMETRY flags (TF_*) since the last TELEMETRY."""
        c = self.dec.counters
        f = 0
        if c[_C_VERSION] != self.seen_version:  # frames of another version since the last one
            f |= pm.TF_MISMATCH
        if self.safety.timeouts != self.seen_timeouts:
            f |= pm.TF_TIMEOUT
        if self.law.saturated and self.safety.drive_ok():
            f |= pm.TF_SATURATED
        if self.safety.refusing:
            f |= pm.TF_REFUSING | pm.TF_MISMATCH
        return f

    def send_telemetry(self):
        o = self.out
        c = self.dec.counters
        o[0] = self.safety.state
        o[1] = self.flags()
        self.seen_version = c[_C_VERSION]
        self.seen_timeouts = self.safety.timeouts
        o[2] = self.wp_id
        o[3] = self.left_mm_s
        o[4] = self.right_mm_s
        o[5] = c[_C_OK] & 0xFFFF
        o[6] = c[_C_CRC] & 0xFFFF
        o[7] = c[_C_VERSION] & 0xFFFF
        o[8] = c[_C_UNKNOWN] & 0xFFFF
        o[9] = c[_C_SEQ_GAP] & 0xFFFF
        o[10] = self.loop_us
        o[11] = safety.diff(self.now_ms, self.t0_ms) & 0x3FFFFFFF
        o[12] = c[pm.C_BADSIG] & 0xFFFF
        o[13] = c[pm.C_REPLAY] & 0xFFFF
        o[14] = self.unsigned & 0xFFFF
        self._send(pm.TELEMETRY)
