"""Frames, angles and sign conventions: stated once, here, and used everywhere.

World frame: ENU, metres. x east, y north, z up. The ground is the plane z = 0.

Yaw, headings and bearings: radians, counter-clockwise positive seen from above,
measured from +x of the frame they are expressed in, wrapped to (-pi, pi].

UGV body: x forward, y left, z up.  A positive yaw rate r turns the UGV left (CCW).
The paper's steering angle alpha = theta - beta is CCW-positive: a waypoint to the
UGV's left has alpha > 0, and the law r = K d sin(alpha) / L then turns it left.

UAV body: FLU (x forward, y left, z up); attitude as ZYX Euler angles (yaw psi, then
pitch theta, then roll phi) taking body vectors to the world.  This is the convention
of the paper's model (Bouabdallah): at psi = 0 the thrust U1 accelerates the UAV by
    a_x = (U1/m) cos(phi) sin(theta)        (positive pitch -> forward, +x)
    a_y = -(U1/m) sin(phi)                  (positive roll  -> right,  -y)
MAVLink (NED world, FRD body) has the same roll and the opposite pitch sign; the
MAVLink adapter is the only place that converts.

UAV camera: fixed under the UAV looking straight down; image top = UAV nose.
Image pixels: u right, v down (OpenCV).  Camera frame (OpenCV): x_c along +u,
y_c along +v, z_c along the optical axis.  Seen in the UAV body:
    x_c = -y_b (right),  y_c = -x_b (backward),  z_c = -z_b (down).
So with the UAV level, a ground point ahead of the UAV appears above the image
centre, a point to its left appears left of the centre, and the image is an
unmirrored top view.

"Level frame": the UAV's yaw-aligned horizontal frame (x forward, y left), origin at
the UAV's nadir on the ground.  Every image measurement used by a control law is
first taken to the level frame by ``ground.core.camera.CameraModel.pixel_to_level``,
which de-rotates the pixel's ray by the UAV's roll and pitch at the frame's time.
"""

from __future__ import annotations

import math

import numpy as np

PI = math.pi
TWO_PI = 2.0 * math.pi

# Camera axes expressed in the UAV body frame (columns: x_c, y_c, z_c).
R_BODY_CAM = np.array(
    [[0.0, -1.0, 0.0],
     [-1.0, 0.0, 0.0],
     [0.0, 0.0, -1.0]]
)


def wrap_angle(a: float) -> float:
    """Wrap an angle in radians to (-pi, pi]."""
    a = math.fmod(a + PI, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - PI


def rot_x(a: float) -> np.ndarray:
    """Right-handed rotation by ``a`` radians about x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Right-handed rotation by ``a`` radians about y."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Right-handed rotation by ``a`` radians about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_to_world(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation taking UAV body (FLU) vectors to ENU: Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def body_to_level(roll: float, pitch: float) -> np.ndarray:
    """Rotation taking UAV body vectors to the level (yaw-aligned) frame."""
    return rot_y(pitch) @ rot_x(roll)


def rotate_body_to_level(roll: np.ndarray, pitch: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``body_to_level(roll, pitch) @ v`` for many attitudes at once (numpy broadcasting):
    ``roll`` and ``pitch`` of shape S (rad), ``v`` of shape S + (3,); returns S + (3,).

    Ry(pitch) @ Rx(roll) written out, for the latency estimator's thousands of
    candidate de-rotations per frame (tests hold it to ``body_to_level``).
    """
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    y1 = cr * y - sr * z
    z1 = sr * y + cr * z
    return np.stack((cp * x + sp * z1, y1, -sp * x + cp * z1), axis=-1)


def level_to_world_xy(x: float, y: float, yaw: float) -> tuple[float, float]:
    """Rotate a horizontal level-frame vector (m) by the UAV's yaw into ENU (m)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def world_to_level_xy(x: float, y: float, yaw: float) -> tuple[float, float]:
    """Inverse of ``level_to_world_xy``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x + s * y, -s * x + c * y
