"""The pure parts of the MAVLink adapter: frame conversion, quaternions, modes, clock map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground.core.clockmap import BootClockMap
from ground.core.frames import body_to_world
from ground.links.mavlink import (PX4_MODES, enu_to_ned, euler_to_quaternion, mode_name,
                                  ned_to_enu, ned_to_enu_euler, px4_custom_mode,
                                  quaternion_to_euler)

angles = st.floats(-1.2, 1.2)
yaws = st.floats(-math.pi, math.pi)

# NED <- ENU axis swap and FRD <- FLU axis flip, as matrices.
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
S_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def quat_matrix(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@settings(max_examples=50, deadline=None)
@given(angles, angles, yaws)
def test_euler_conversion_is_the_same_rotation(roll, pitch, yaw):
    """ENU/FLU attitude and its NED/FRD conversion describe one physical rotation:
    R_ned_frd = T R_enu_flu S (checked with matrices, not with the formula itself)."""
    r, p, y = ned_to_enu_euler(roll, pitch, yaw)        # read roll/pitch/yaw as NED
    r_ned = quat_matrix(euler_to_quaternion(roll, pitch, yaw))
    r_enu = body_to_world(r, p, y)
    assert np.allclose(T_NED_ENU @ r_enu @ S_FLU_FRD, r_ned, atol=1e-9)
    assert np.allclose(ned_to_enu_euler(r, p, y), (roll, pitch, math.remainder(yaw, 2 * math.pi)),
                       atol=1e-9) or abs(abs(yaw) - math.pi) < 1e-9


@settings(max_examples=50, deadline=None)
@given(angles, angles, yaws)
def test_quaternion_round_trip(roll, pitch, yaw):
    q = euler_to_quaternion(roll, pitch, yaw)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    r, p, y = quaternion_to_euler(q)
    assert math.isclose(r, roll, abs_tol=1e-9) and math.isclose(p, pitch, abs_tol=1e-9)
    assert abs(math.remainder(y - yaw, 2 * math.pi)) < 1e-9


def test_vectors_and_yaw_conventions():
    assert ned_to_enu(1.0, 2.0, -3.0) == (2.0, 1.0, 3.0)     # north 1, east 2, 3 m up
    assert enu_to_ned(*ned_to_enu(4.0, -5.0, 6.0)) == (4.0, -5.0, 6.0)
    # MAVLink yaw 0 = north -> ENU yaw pi/2; MAVLink yaw pi/2 = east -> ENU 0.
    assert math.isclose(ned_to_enu_euler(0.0, 0.0, 0.0)[2], math.pi / 2)
    assert math.isclose(ned_to_enu_euler(0.0, 0.0, math.pi / 2)[2], 0.0, abs_tol=1e-12)
    # Nose down in FRD is negative pitch; in FLU (``ground.core.frames``) positive.
    assert ned_to_enu_euler(0.1, -0.2, 0.0)[:2] == (0.1, 0.2)


def test_px4_custom_mode_encoding():
    # px4_custom_mode.h: main mode in bits 16-23, sub mode in bits 24-31.
    assert px4_custom_mode(6) == 393216 == PX4_MODES["OFFBOARD"]
    assert PX4_MODES["AUTO.LOITER"] == 50593792
    assert mode_name("px4", 50593792) == "AUTO.LOITER"
    assert mode_name("ardupilot", 20) == "GUIDED_NOGPS"
    assert mode_name("ardupilot", 4) == "GUIDED"


def test_clockmap_recovers_offset_and_drift_under_latency():
    rng = np.random.default_rng(3)
    offset, drift = 12.345, 80e-6    # session = remote + offset + drift * remote
    cm = BootClockMap()
    for k in range(6000):            # 60 s at 100 Hz
        b = 100.0 + 0.01 * k
        latency = 0.002 + rng.exponential(0.015)
        cm.update(b, b + offset + drift * b + latency)
    for b in (110.0, 130.0, 159.0):
        assert abs(cm.offset(b) - (offset + drift * b) - 0.002) < 0.0015
    assert abs(cm.drift - drift) < 40e-6


def test_clockmap_restarts_after_a_reboot():
    cm = BootClockMap()
    for k in range(300):
        cm.update(50.0 + 0.01 * k, 10.0 + 0.01 * k)
    assert math.isclose(cm.offset(52.0), -40.0, abs_tol=1e-9)
    cm.update(0.5, 13.5)             # booted again: remote time went back
    assert math.isclose(cm.offset(0.5), 13.0, abs_tol=1e-9)
    with pytest.raises(ValueError):
        BootClockMap().offset(0.0)
