"""Tilt compensation, proved in closed loop.

A point-mass UAV (``ground.core.servo.PointMassUav``: the paper's translational model with a
first-order attitude loop) hovers at 3 m or 8 m over a UGV; its camera is fixed under
it and tilts with it.  Every frame (30 fps) the UGV's true level-frame position is
projected to a pixel with the UAV's actual attitude (``level_to_pixel``), then taken
back to metres either with that attitude (``pixel_to_level(..., roll, pitch)``: the
compensated chain every control law uses) or as if the camera were level (the naive
chain).  The DES bank smooths it, the 50 Hz servo law runs on ``predict_to`` and the
DES trend, physics runs at 1 kHz.

Without compensation the image shift z tan(tilt) feeds back positively and the UAV
rocks at the tilt limit; with it the UAV converges with a few degrees of tilt.
"""

import math

import numpy as np
import pytest

from ground.core.camera import default_camera
from ground.core.des import DESBank
from ground.core.servo import PointMassUav, ServoGains, servo_law, tilt_of

FPS = 30.0
DT = 0.001
CTRL_EVERY = 20          # 50 Hz control from 1 kHz physics


def fly(z, tau, compensated, ugv=(0.5, 0.0), ugv_vel=(0.0, 0.0), duration=20.0,
        pixel_noise=0.0, seed=0):
    """Run the loop; return arrays t, ex, ey (true error, m) and tilt (rad)."""
    cam = default_camera()
    uav = PointMassUav(tau=tau)
    bank = DESBank()
    gains = ServoGains()
    rng = np.random.default_rng(seed)
    next_frame = 0.0
    cmd = (0.0, 0.0)
    log = []
    for i in range(int(duration / DT)):
        t = i * DT
        gx, gy = ugv[0] + ugv_vel[0] * t, ugv[1] + ugv_vel[1] * t
        if t >= next_frame - 1e-12:
            next_frame += 1.0 / FPS
            ex, ey = gx - uav.x, gy - uav.y          # yaw 0: level frame = world axes
            u, v = cam.level_to_pixel(ex, ey, z, uav.roll, uav.pitch)
            if pixel_noise:
                u += rng.normal(0.0, pixel_noise)
                v += rng.normal(0.0, pixel_noise)
            if compensated:
                mx, my = cam.pixel_to_level(u, v, z, uav.roll, uav.pitch)
            else:
                mx, my = cam.pixel_to_level(u, v, z)
            bank.update(t, math.hypot(mx, my), 0.0, mx, my)
        if i % CTRL_EVERY == 0:
            p = bank.predict_to(t)
            if p is not None:
                cmd = servo_law((p[2], p[3]), bank.e_dot, gains)
        uav.step(DT, *cmd)
        if i % 10 == 0:
            log.append((t, gx - uav.x, gy - uav.y, tilt_of(uav.roll, uav.pitch)))
    a = np.array(log)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


CASES = [(z, tau) for z in (3.0, 8.0) for tau in (0.05, 0.3)]


@pytest.mark.parametrize("z,tau", CASES)
def test_1d_uncompensated_falls_into_a_limit_cycle(z, tau):
    t, ex, ey, tilt = fly(z, tau, compensated=False)
    late = t > 10.0
    # Rocking at (nearly) the 20 degree limit for the whole second half ...
    assert np.degrees(tilt[late].max()) > 15.0
    # ... with an error that never settles (cm level or worse) and keeps changing sign.
    assert np.abs(ex[late]).max() > 0.02
    assert np.any(np.diff(np.sign(ex[late])) != 0)


@pytest.mark.parametrize("z,tau", CASES)
def test_1d_compensated_converges_with_small_tilt(z, tau):
    t, ex, ey, tilt = fly(z, tau, compensated=True)
    assert np.degrees(tilt.max()) <= 7.0
    assert abs(ex[-1]) < 0.005 and abs(ey[-1]) < 1e-9
    assert np.degrees(tilt[t > 10.0].max()) < 0.5


@pytest.mark.parametrize("z,tau", [(3.0, 0.1), (8.0, 0.3)])
def test_2d_both_behaviours(z, tau):
    ugv = (0.4, -0.3)
    t, ex, ey, tilt = fly(z, tau, compensated=False, ugv=ugv)
    late = t > 10.0
    # In 2-D the naive loop may settle into an orbit rather than a back-and-forth
    # rocking, but always at a large tilt and with the UGV wandering in the image.
    assert np.degrees(tilt[late].min()) > 5.0      # never settles
    assert np.degrees(tilt[late].max()) > 8.0
    assert np.hypot(ex[late], ey[late]).max() > 0.05
    t, ex, ey, tilt = fly(z, tau, compensated=True, ugv=ugv)
    assert np.degrees(tilt.max()) <= 7.0
    assert math.hypot(ex[-1], ey[-1]) < 0.005


def test_compensated_follows_a_moving_ugv_under_pixel_noise():
    # UGV driving at 0.15 m/s diagonally, 0.3 px centroid noise, 5 m altitude.
    t, ex, ey, tilt = fly(5.0, 0.15, compensated=True, ugv=(0.3, 0.2), ugv_vel=(0.1, -0.11),
                          pixel_noise=0.3, seed=3)
    late = t > 10.0
    assert np.degrees(tilt.max()) <= 7.0
    assert np.hypot(ex[late], ey[late]).max() < 0.03
