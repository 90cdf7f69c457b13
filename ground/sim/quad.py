"""The simulated UAV: Bouabdallah's quadrotor model with an inner autopilot loop.

Model (S. Bouabdallah, R. Siegwart, "Full control of a quadrotor", IROS 2007, as cited
by the reference paper), with the paper's parameter table:

- rigid body of mass m and diagonal inertia (Ix, Iy, Iz), body frame FLU; attitude
  as ZYX Euler angles (roll phi, pitch theta, yaw psi) exactly as ``ground.core.frames``:
  positive pitch accelerates +x, positive roll accelerates -y (at yaw 0);
- four rotors in "+" configuration: 1 front (+x), 2 right (-y), 3 rear (-x),
  4 left (+y); rotors 1 and 3 spin counter-clockwise seen from above, 2 and 4
  clockwise.  Rotor i gives thrust b*Omega_i^2 along body +z and a reaction
  (drag) torque d*Omega_i^2 against its spin:
      U1 = b (O1^2 + O2^2 + O3^2 + O4^2)          total thrust (N)
      U2 = b (O4^2 - O2^2)    roll  torque / l    (left rotor up rolls +)
      U3 = b (O3^2 - O1^2)    pitch torque / l    (rear rotor up pitches nose down, +)
      U4 = d (O2^2 + O4^2 - O1^2 - O3^2)          yaw torque (N m)
- rotor inertia Jr with the gyroscopic torque of the rotors' net angular momentum
  h = -Jr*Omega_r along body z, Omega_r = O2 + O4 - O1 - O3:
      Ix p' = (Iy - Iz) q r + Jr Omega_r q + l U2
      Iy q' = (Iz - Ix) p r - Jr Omega_r p + l U3
      Iz r' = (Ix - Iy) p q + U4
  (Bouabdallah prints the Jr terms with the opposite sign for his spin directions;
  the form here follows from -omega x h with the spin directions stated above.)
- translation in ENU: m a = R(phi, theta, psi) [0, 0, U1] - m g e_z - c v, so at
  psi = 0  a_x = (U1/m) cos(phi) sin(theta),  a_y = -(U1/m) sin(phi).
- the ground: the UAV rests level on z = 0 until its thrust lifts it.

Rotor speeds are algebraic (set by the mixer each sub-step, then saturated to
[omega_min, omega_max]): with Jr = 6e-7 kg m^2 a rotor's own spin-up is far faster
than the body, and the motor lag is not in the paper's model.

Inner loop (the "internal autopilot" the paper relies on), run at every sub-step:
PD on roll, pitch and yaw producing angular accelerations (natural frequency and
damping from the scenario), PD on altitude producing vertical acceleration (limited),
thrust U1 = m (g + a_z) / (cos phi cos theta), then the mixer above inverted, with
yaw given the least priority (the paper's d = 1e-9 N m s^2 leaves very little yaw
authority; a yaw demand never steals thrust or roll/pitch torque).

The table's arm length is 1 m (see ``ground.sim.scenario.UavConfig``): a unit slip
for this airframe, kept as the default; the inner loop works in angular
accelerations so it is unaffected unless a rotor saturates.

Pure float math, no numpy in the hot path: the dynamics run hundreds of times faster
than real time.
"""

from __future__ import annotations

import math

G = 9.81


class Quadcopter:
    """Quadrotor with its inner attitude/altitude/yaw controller.

    ``command(roll_d, pitch_d, yaw_d, z_d)`` (rad, rad, rad, m) sets the autopilot's
    targets; ``step(dt)`` advances the model by ``dt`` seconds in sub-steps of at most
    ``substep`` seconds.  State: ``position`` (m, ENU), ``velocity`` (m/s, ENU),
    ``attitude`` (roll, pitch, yaw; rad), ``rates`` (body p, q, r; rad/s),
    ``rotor_speeds`` (rad/s).
    """

    def __init__(self, x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0, *,
                 mass: float = 1.4, b: float = 1.3e-5, d: float = 1e-9, jr: float = 6e-7,
                 arm: float = 1.0, ix: float = 0.02582, iy: float = 0.02616, iz: float = 0.04543,
                 linear_drag: float = 0.0, omega_max: float = 800.0, omega_min: float = 0.0,
                 attitude_wn: float = 15.0, attitude_zeta: float = 0.9,
                 yaw_wn: float = 3.0, yaw_zeta: float = 1.0,
                 altitude_wn: float = 2.0, altitude_zeta: float = 1.0,
                 max_vertical_accel: float = 4.0, max_tilt: float = math.radians(35.0),
                 substep: float = 0.005):
        if min(mass, b, d, arm, ix, iy, iz, omega_max, substep) <= 0.0 or jr < 0.0:
            raise ValueError("quadcopter parameters must be positive")
        if 4.0 * b * omega_max * omega_max <= mass * G:
            raise ValueError("omega_max gives less thrust than the weight: the UAV cannot hover")
        self.m, self.b, self.d, self.jr, self.l = mass, b, d, jr, arm
        self.ix, self.iy, self.iz = ix, iy, iz
        self.c_lin = linear_drag
        self.omega_max, self.omega_min = omega_max, omega_min
        self.kp_att, self.kd_att = attitude_wn ** 2, 2.0 * attitude_zeta * attitude_wn
        self.kp_yaw, self.kd_yaw = yaw_wn ** 2, 2.0 * yaw_zeta * yaw_wn
        self.kp_z, self.kd_z = altitude_wn ** 2, 2.0 * altitude_zeta * altitude_wn
        self.max_az = max_vertical_accel
        self.max_tilt = max_tilt
        self.substep = substep
        # state
        self.x, self.y, self.z = float(x), float(y), float(z)
        self.vx = self.vy = self.vz = 0.0
        self.phi = self.theta = 0.0
        self.psi = float(yaw)
        self.p = self.q = self.r = 0.0
        self.o1 = self.o2 = self.o3 = self.o4 = 0.0
        self.t = 0.0
        # autopilot targets
        self.roll_d = self.pitch_d = 0.0
        self.yaw_d = float(yaw)
        self.z_d = float(z)
        self.u1_cmd: float | None = None  # a direct collective thrust (N) replaces the altitude loop

    @classmethod
    def from_scenario(cls, sc) -> "Quadcopter":
        """The UAV of a ``ground.sim.scenario.Scenario`` at its start position."""
        u = sc.uav
        q = cls(u.start[0], u.start[1], u.start_z, u.yaw, mass=u.mass, b=u.thrust_coeff,
                d=u.drag_coeff, jr=u.rotor_inertia, arm=u.arm_length, ix=u.ix, iy=u.iy,
                iz=u.iz, linear_drag=u.linear_drag, omega_max=u.omega_max,
                omega_min=u.omega_min, attitude_wn=u.attitude_wn,
                attitude_zeta=u.attitude_zeta, yaw_wn=u.yaw_wn, yaw_zeta=u.yaw_zeta,
                altitude_wn=u.altitude_wn, altitude_zeta=u.altitude_zeta,
                max_vertical_accel=u.max_vertical_accel,
                max_tilt=math.radians(u.max_tilt_deg), substep=u.substep_s)
        if u.start_z > 0.0:  # starting in the air: at hover, not falling
            q.set_hover()
        return q

    # ------------------------------------------------------------------ interface
    def command(self, roll_d: float, pitch_d: float, yaw_d: float, z_d: float) -> None:
        """Autopilot targets: roll, pitch (rad, clamped to the max tilt), yaw (rad), altitude (m)."""
        mt = self.max_tilt
        self.roll_d = mt if roll_d > mt else (-mt if roll_d < -mt else float(roll_d))
        self.pitch_d = mt if pitch_d > mt else (-mt if pitch_d < -mt else float(pitch_d))
        self.yaw_d = float(yaw_d)
        self.z_d = float(z_d) if z_d > 0.0 else 0.0
        self.u1_cmd = None

    def command_thrust(self, roll_d: float, pitch_d: float, yaw_d: float, thrust: float) -> None:
        """Attitude targets (rad) with a normalised collective thrust in [0, 1] instead of
        an altitude: U1 = thrust * 4 b omega_max^2 (N), no tilt compensation -- what
        PX4 does with SET_ATTITUDE_TARGET.thrust.  ``command`` returns to the altitude loop."""
        z_keep = self.z_d
        self.command(roll_d, pitch_d, yaw_d, z_keep)
        self.u1_cmd = min(1.0, max(0.0, float(thrust))) * self.max_thrust

    @property
    def max_thrust(self) -> float:
        """Collective thrust (N) with every rotor at omega_max."""
        return 4.0 * self.b * self.omega_max * self.omega_max

    def set_hover(self) -> None:
        """Rotor speeds for a level hover (used when a run starts in the air)."""
        self.o1 = self.o2 = self.o3 = self.o4 = self.hover_omega

    @property
    def hover_omega(self) -> float:
        """Rotor speed (rad/s) of a level hover."""
        return math.sqrt(self.m * G / (4.0 * self.b))

    def step(self, dt: float) -> None:
        """Advance by ``dt`` seconds (controller and model, sub-stepped)."""
        if dt <= 0.0:
            return
        n = int(math.ceil(dt / self.substep - 1e-9))
        h = dt / n
        for _ in range(n):
            self._substep(h)
        self.t += dt

    def _substep(self, h: float) -> None:
        # Locals for speed: this is the hot path of the dynamics benchmark.
        m, b, d, jr, l = self.m, self.b, self.d, self.jr, self.l
        ix, iy, iz = self.ix, self.iy, self.iz
        phi, theta, psi = self.phi, self.theta, self.psi
        p, q, r = self.p, self.q, self.r
        z, vz = self.z, self.vz
        cph, sph = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        cps, sps = math.cos(psi), math.sin(psi)

        # ---- autopilot: PD to angular and vertical accelerations
        kp, kd = self.kp_att, self.kd_att
        acc_phi = kp * (self.roll_d - phi) - kd * p
        acc_th = kp * (self.pitch_d - theta) - kd * q
        e_psi = self.yaw_d - psi
        if e_psi > math.pi or e_psi <= -math.pi:
            e_psi = (e_psi + math.pi) % (2.0 * math.pi) - math.pi
        acc_psi = self.kp_yaw * e_psi - self.kd_yaw * r
        az = self.kp_z * (self.z_d - z) - self.kd_z * vz
        maz = self.max_az
        az = maz if az > maz else (-maz if az < -maz else az)
        tilt = cph * cth
        if tilt < 0.5:
            tilt = 0.5
        u1 = m * (G + az) / tilt if self.u1_cmd is None else self.u1_cmd
        # ---- mixer (inverse of the U1..U4 map), yaw last
        s = u1 / b
        a = ix * acc_phi / (l * b)           # O4^2 - O2^2
        c = iy * acc_th / (l * b)            # O3^2 - O1^2
        room = 0.5 * s - abs(a) - abs(c)     # keeps every O_i^2 >= 0 before yaw
        yw = iz * acc_psi / d                # (O2^2 + O4^2) - (O1^2 + O3^2)
        if room < 0.0:
            room = 0.0
        yw = room if yw > room else (-room if yw < -room else yw)
        hi, lo = self.omega_max * self.omega_max, self.omega_min * self.omega_min
        w4 = 0.25 * (s + yw) + 0.5 * a
        w2 = 0.25 * (s + yw) - 0.5 * a
        w3 = 0.25 * (s - yw) + 0.5 * c
        w1 = 0.25 * (s - yw) - 0.5 * c
        w1 = hi if w1 > hi else (lo if w1 < lo else w1)
        w2 = hi if w2 > hi else (lo if w2 < lo else w2)
        w3 = hi if w3 > hi else (lo if w3 < lo else w3)
        w4 = hi if w4 > hi else (lo if w4 < lo else w4)
        o1, o2, o3, o4 = math.sqrt(w1), math.sqrt(w2), math.sqrt(w3), math.sqrt(w4)
        self.o1, self.o2, self.o3, self.o4 = o1, o2, o3, o4

        # ---- model with the saturated rotor speeds
        thrust = b * (w1 + w2 + w3 + w4)
        om_r = o2 + o4 - o1 - o3
        tx = l * b * (w4 - w2)
        ty = l * b * (w3 - w1)
        tz = d * (w2 + w4 - w1 - w3)
        dp = ((iy - iz) * q * r + jr * om_r * q + tx) / ix
        dq = ((iz - ix) * p * r - jr * om_r * p + ty) / iy
        dr = ((ix - iy) * p * q + tz) / iz
        # thrust direction R e_z in ENU
        tm = thrust / m
        ax = (cph * sth * cps + sph * sps) * tm
        ay = (cph * sth * sps - sph * cps) * tm
        azw = cph * cth * tm - G
        if self.c_lin > 0.0:
            k = self.c_lin / m
            ax -= k * self.vx
            ay -= k * self.vy
            azw -= k * vz
        # semi-implicit Euler: rates, then angles from the new rates
        p += dp * h
        q += dq * h
        r += dr * h
        tth = sth / cth
        phi += (p + (q * sph + r * cph) * tth) * h
        theta += (q * cph - r * sph) * h
        psi += ((q * sph + r * cph) / cth) * h
        if psi > math.pi or psi <= -math.pi:
            psi = (psi + math.pi) % (2.0 * math.pi) - math.pi
        vx = self.vx + ax * h
        vy = self.vy + ay * h
        vz = vz + azw * h
        x = self.x + vx * h
        y = self.y + vy * h
        z = z + vz * h
        if z <= 0.0 and vz <= 0.0:
            # resting on the ground, level, until the thrust exceeds the weight
            z = vz = vx = vy = 0.0
            x, y = self.x, self.y
            phi = theta = 0.0
            p = q = 0.0
        self.phi, self.theta, self.psi = phi, theta, psi
        self.p, self.q, self.r = p, q, r
        self.x, self.y, self.z = x, y, z
        self.vx, self.vy, self.vz = vx, vy, vz

    # ------------------------------------------------------------------ read-outs
    @property
    def position(self) -> tuple[float, float, float]:
        """(x, y, z) in m, ENU; z is the camera's height above the ground."""
        return (self.x, self.y, self.z)

    @property
    def velocity(self) -> tuple[float, float, float]:
        """(vx, vy, vz) in m/s, ENU."""
        return (self.vx, self.vy, self.vz)

    @property
    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad, ``ground.core.frames`` convention."""
        return (self.phi, self.theta, self.psi)

    @property
    def rates(self) -> tuple[float, float, float]:
        """Body angular rates (p, q, r) in rad/s (FLU)."""
        return (self.p, self.q, self.r)

    @property
    def rotor_speeds(self) -> tuple[float, float, float, float]:
        """Rotor speeds (rad/s): front, right, rear, left."""
        return (self.o1, self.o2, self.o3, self.o4)

    @property
    def on_ground(self) -> bool:
        return self.z <= 0.0

    def state(self) -> tuple[float, ...]:
        """Everything that evolves, for determinism checks and records."""
        return (self.x, self.y, self.z, self.vx, self.vy, self.vz,
                self.phi, self.theta, self.psi, self.p, self.q, self.r)
