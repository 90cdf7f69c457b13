"""The constant bias of a UAV's reported roll and pitch, from tilt against acceleration.

A multirotor holding its altitude accelerates horizontally by
a = g (tan(pitch), -tan(roll) / cos(pitch)) in its level frame (``ground.core.frames``
signs: positive pitch forward, positive roll to the right, i.e. -y).  Over a window of
T seconds the mean of that acceleration equals the change of velocity divided by T.
An autopilot's attitude estimate carries a bias of a fraction of a degree (level
calibration, AHRS_TRIM_X/Y in ArduPilot, is never perfect); the reported tilts then
imply an acceleration that the velocity (from GPS) does not show:

    b_accel = mean(a(reported tilt)) - (v(t) - v(t - T)) / T,
    bias_pitch = atan(b_accel_x / g),  bias_roll = -atan(b_accel_y / g).

The tilt noise averages out over the window, and the GPS velocity error enters only
as a difference over T (a 0.05 m/s error over 20 s is 0.015 degrees).  The estimate
assumes the yaw held (the level frame does not turn within the window) and no wind.

Pure: samples in, numbers out.  Units: s, rad, m/s.
"""

from __future__ import annotations

import math
from collections import deque

G = 9.81


def tilt_acceleration(roll: float, pitch: float) -> tuple[float, float]:
    """Horizontal acceleration (m/s^2, level frame) of a multirotor holding altitude
    at ``roll``, ``pitch`` (rad)."""
    return G * math.tan(pitch), -G * math.tan(roll) / math.cos(pitch)


class TiltBiasEstimator:
    """``add(t, roll, pitch, vx, vy)`` at a steady rate (reported attitude, rad; reported
    velocity in the level frame, m/s); ``bias`` is (roll, pitch) in rad once
    ``window_s`` of samples are in, else None."""

    def __init__(self, window_s: float = 20.0):
        if not window_s > 0:
            raise ValueError("the bias window must be > 0 s")
        self.window = float(window_s)
        self._s: deque[tuple[float, float, float, float, float]] = deque()
        self._sum_ax = self._sum_ay = self._sum_h = 0.0
        self.bias: tuple[float, float] | None = None

    def add(self, t: float, roll: float, pitch: float, vx: float, vy: float) -> None:
        s = self._s
        if s and t <= s[-1][0]:
            return
        ax, ay = tilt_acceleration(roll, pitch)
        if s:
            # The previous sample's acceleration held until this one (rectangle rule,
            # the same rule the velocity difference integrates exactly).
            h = t - s[-1][0]
            self._sum_ax += s[-1][1] * h
            self._sum_ay += s[-1][2] * h
            self._sum_h += h
        s.append((t, ax, ay, vx, vy))
        while len(s) > 2 and t - s[1][0] >= self.window:
            t0, ax0, ay0 = s[0][0], s[0][1], s[0][2]
            h = s[1][0] - t0
            self._sum_ax -= ax0 * h
            self._sum_ay -= ay0 * h
            self._sum_h -= h
            s.popleft()
        span = self._sum_h
        if span >= self.window * 0.999:
            bx = (self._sum_ax - (vx - s[0][3])) / span
            by = (self._sum_ay - (vy - s[0][4])) / span
            self.bias = (-math.atan(by / G), math.atan(bx / G))
