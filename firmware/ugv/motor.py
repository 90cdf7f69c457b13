"""Motor driver for the two common H-bridge wirings; it receives its pins, never picks them.

``Motor(a, b=None, dir_pin=None, dir2_pin=None, invert=False, freq_hz=20000,
min_duty_e4=0, deadband_e4=0, brake=False)``:

* two PWM inputs per motor (DRV8833, L9110S): give ``a`` and ``b`` (PWM objects).
  Forward drives ``a`` with the duty, ``b`` low; reverse the other way round; coast is
  both low, brake both high.
* PWM + direction (TB6612FNG, L298N with EN, Cytron-style boards): give ``a`` (the PWM
  / EN input) and ``dir_pin`` (an output Pin), plus ``dir2_pin`` for drivers with two
  direction inputs (TB6612 IN1/IN2, L298N IN1/IN2): coast = both low, brake = both
  high with full PWM.  With a single direction pin, stopping is PWM 0 (coast).

``set(duty_e4)`` takes a signed duty in 1e-4 of full scale (-10000..10000; positive =
forward after ``invert``).  Commands with ``|duty| <= deadband_e4`` stop; others map
linearly onto ``min_duty_e4..10000`` so the motor's static friction is overcome.
``stop()`` coasts or brakes.
PWM objects need ``duty_u16(v)`` and ``freq(hz)``; pins need ``value(v)``.
Allocation-free after construction.
"""

try:
    from micropython import const
except ImportError:
    from protocol.compat import const

_FULL = const(10000)
_U16 = const(65535)


class Motor:
    """One DC motor on an H-bridge (see the module docstring for the wirings)."""

    def __init__(self, a, b=None, dir_pin=None, dir2_pin=None, invert=False, freq_hz=20000,
                 min_duty_e4=0, deadband_e4=0, brake=False):
        if b is None and dir_pin is None:
            raise ValueError("a motor needs a second PWM (b) or a direction pin")
        self.a = a
        self.b = b
        self.dir = dir_pin
        self.dir2 = dir2_pin
        self.sign = -1 if invert else 1
        self.min_duty = min_duty_e4
        self.deadband = deadband_e4
        self.brake = brake
        a.freq(freq_hz)
        if b is not None:
            b.freq(freq_hz)
        self.stop()

    def stop(self):
        """Coast (outputs low) or brake (outputs high), as configured."""
        if self.b is not None:
            v = _U16 if self.brake else 0
            self.a.duty_u16(v)
            self.b.duty_u16(v)
            return
        d1 = self.dir
        d2 = self.dir2
        if d1 is not None and d2 is not None:
            if self.brake:
                d1.value(1)
                d2.value(1)
                self.a.duty_u16(_U16)
                return
            d1.value(0)
            d2.value(0)
        self.a.duty_u16(0)

    def set(self, duty_e4):
        """Drive at a signed duty in 1e-4 of full scale (clamped to +-10000)."""
        d = duty_e4 * self.sign
        if d > _FULL:
            d = _FULL
        elif d < -_FULL:
            d = -_FULL
        m = d if d >= 0 else -d
        if m <= self.deadband or m == 0:
            self.stop()
            return
        u = (self.min_duty + m * (_FULL - self.min_duty) // _FULL) * _U16 // _FULL
        if self.b is not None:
            if d > 0:
                self.b.duty_u16(0)
                self.a.duty_u16(u)
            else:
                self.a.duty_u16(0)
                self.b.duty_u16(u)
            return
        d1 = self.dir
        if d1 is not None:
            d1.value(1 if d > 0 else 0)
        d2 = self.dir2
        if d2 is not None:
            d2.value(0 if d > 0 else 1)
        self.a.duty_u16(u)
