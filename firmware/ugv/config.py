"""UGV configuration: defaults (the paper's L and K, the robot's geometry), ranges, overrides.

One dict holds every setting, keys carrying their unit (``_mm``, ``_mm_s``, ``_e4`` =
1e-4 of the SI unit, ``_ms``, ``_hz``).  ``load(path)`` starts from ``DEFAULTS``, applies a
``config.json`` written by ``agc flash --config`` and range-checks the result; CONFIG
frames change the six link-settable keys at run time (``check_wire``/``apply_wire``, field
order from ``protocol.messages``).  Nothing is applied when anything is out of range.

Works on CPython too (``ground.infra.firmware_files.load_firmware_module("config")``), so the
ground side validates a config file with the very same ranges before flashing it.
"""

from protocol import messages as _pm

DEFAULTS = {
    # control law (the paper: K = 0.1 1/s, L = 0.15 m) and limits, CONFIG-settable
    "k_e4": 1000,  # K, 1e-4 1/s
    "l_mm": 150,  # L, mm: the point ahead of the axle that is steered onto the waypoint
    "vmax_mm_s": 500,  # wheel speed limit, mm/s (saturation keeps the curvature)
    "accel_mm_s2": 0,  # wheel acceleration (slew) limit, mm/s^2; 0 = none
    "timeout_ms": 100,  # link timeout: no valid SETPOINT for this long -> FAILSAFE
    "telem_hz": 10,  # TELEMETRY rate, Hz; 0 = only on request (HELLO)
    # geometry and motors
    "track_mm": 200,  # W, distance between the wheel contact points, mm
    "wheel_radius_mm": 35,  # wheel radius, mm
    "motor_rpm": 150,  # wheel speed at full duty (no load), rev/min
    "invert_left": False,  # swap the left motor's direction (wired backwards)
    "invert_right": False,
    "pwm_hz": 20000,  # PWM frequency, Hz (20 kHz: above hearing)
    "min_duty_e4": 0,  # duty (1e-4) the motor needs to start turning; |cmd| maps above it
    "deadband_e4": 0,  # commands with |duty| <= this (1e-4) stop the motor
    "brake": False,  # stopped motors: True = short brake, False = coast
    # link and loop
    "baud": 9600,  # UART baud rate (an XBee's factory setting)
    "tick_ms": 10,  # control period, ms
    "wdt_ms": 1000,  # hardware watchdog timeout, ms (0 = no watchdog)
}

# key -> (lo, hi) inclusive; bools are checked for type only.
RANGES = {
    "k_e4": (1, 10000),
    "l_mm": (20, 2000),
    "vmax_mm_s": (1, 5000),
    "accel_mm_s2": (0, 65535),
    "timeout_ms": (20, 5000),
    "telem_hz": (0, 50),
    "track_mm": (50, 1000),
    "wheel_radius_mm": (5, 500),
    "motor_rpm": (1, 5000),
    "pwm_hz": (100, 100000),
    "min_duty_e4": (0, 5000),
    "deadband_e4": (0, 5000),
    "baud": (1200, 1000000),
    "tick_ms": (2, 50),
    "wdt_ms": (0, 8000),
}

# The six CONFIG / ACK fields in wire order, as the protocol defines them.
WIRE_KEYS = tuple(f[0] for f in _pm.MESSAGES[_pm.CONFIG][1])


def check_value(key, value):
    """Return None when value is acceptable for key, else a one-line reason."""
    if key not in DEFAULTS:
        return "unknown key %r (known: %s)" % (key, ", ".join(sorted(DEFAULTS)))
    if isinstance(DEFAULTS[key], bool):
        if not isinstance(value, bool):
            return "%s must be true or false, not %r" % (key, value)
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        return "%s must be an integer, not %r" % (key, value)
    lo, hi = RANGES[key]
    if value < lo or value > hi:
        return "%s = %d is out of range %d..%d" % (key, value, lo, hi)
    return None


def check(cfg):
    """Raise ValueError naming the first bad key of a whole configuration."""
    for key in sorted(cfg):
        why = check_value(key, cfg[key])
        if why:
            raise ValueError(why)


def merged(overrides=None):
    """DEFAULTS updated with overrides (a dict), range-checked; a new dict."""
    cfg = dict(DEFAULTS)
    if overrides:
        for key in overrides:
            why = check_value(key, overrides[key])
            if why:
                raise ValueError(why)
            cfg[key] = overrides[key]
    return cfg


def load(path="config.json"):
    """The configuration: DEFAULTS overridden by the JSON object in path, if it exists.

    A malformed file raises ValueError naming the problem (the board then refuses to
    drive and reports ST_ERROR rather than run with a half-applied configuration).
    """
    import json

    try:
        f = open(path)
    except OSError:
        return dict(DEFAULTS)
    try:
        try:
            data = json.load(f)
        except ValueError:
            raise ValueError("%s is not valid JSON" % path)
    finally:
        f.close()
    if not isinstance(data, dict):
        raise ValueError("%s must hold one JSON object of settings" % path)
    return merged(data)


def check_wire(values):
    """Index of the first out-of-range CONFIG field in values (wire order), or -1."""
    i = 0
    for key in WIRE_KEYS:
        lo, hi = RANGES[key]
        v = values[i]
        if v < lo or v > hi:
            return i
        i += 1
    return -1


def apply_wire(cfg, values):
    """Store the six CONFIG fields (already checked) into cfg."""
    i = 0
    for key in WIRE_KEYS:
        cfg[key] = values[i]
        i += 1


def wire_values(cfg, out, start=0):
    """Write the six CONFIG fields of cfg into out[start:start + 6] (for ACK frames)."""
    i = start
    for key in WIRE_KEYS:
        out[i] = cfg[key]
        i += 1


def full_duty_mm_s(cfg):
    """Wheel rim speed at full duty, mm/s: 2 pi r rpm / 60 (pi ~= 355/113, integers)."""
    return max(1, cfg["motor_rpm"] * cfg["wheel_radius_mm"] * 710 // (113 * 60))
