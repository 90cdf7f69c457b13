"""The simulated world: time, the UGV and the UAV of a scenario, stepped together.

``World(scenario, seed)`` holds ``t`` (s), ``ugv`` (``ground.sim.ugv.DiffDrive``) and
``uav`` (``ground.sim.quad.Quadcopter``), both at the scenario's start.  Commands go
to the robots directly (``world.ugv.command(v_l, v_r)``, ``world.uav.command(...)``);
``world.step(dt)`` advances both by ``dt`` seconds.  ``world.render()`` draws the UAV
camera's frame of the current state (the renderer is made on first use, so a
dynamics-only run never builds a texture).

Determinism: everything random (wheel slip, image noise) draws from generators
seeded by ``seed``; the same scenario, seed and command sequence give the same run.
"""

from __future__ import annotations

import numpy as np

from ground.core.camera import CameraModel
from ground.sim.quad import Quadcopter
from ground.sim.scenario import Scenario, load_scenario
from ground.sim.ugv import DiffDrive


class World:
    """Both robots and the clock.  ``scenario`` is a ``Scenario`` or a name/path."""

    def __init__(self, scenario: Scenario | str = "paper", seed: int = 0):
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.seed = int(seed)
        self.t = 0.0
        self.steps = 0
        self.ugv = DiffDrive.from_scenario(scenario, seed=self.seed)
        self.uav = Quadcopter.from_scenario(scenario)
        self.camera: CameraModel = scenario.camera.model()
        self.rng = np.random.default_rng(self.seed)
        self._renderer = None

    def step(self, dt: float | None = None) -> None:
        """Advance both robots by ``dt`` seconds (default the scenario's ``limits.step_s``)."""
        if dt is None:
            dt = self.scenario.limits.step_s
        self.ugv.step(dt)
        self.uav.step(dt)
        self.t += dt
        self.steps += 1

    @property
    def renderer(self):
        """The ``ground.sim.render.Renderer`` of this world (built on first use)."""
        if self._renderer is None:
            from ground.sim.render import Renderer
            self._renderer = Renderer(self.scenario, self.camera, seed=self.seed)
        return self._renderer

    def render(self, noise: bool = True) -> np.ndarray:
        """The UAV camera's frame now (BGR uint8), noise from the world's seeded rng."""
        return self.renderer.render(self.uav.position, self.uav.attitude, self.ugv.pose,
                                    rng=self.rng, noise=noise)

    def render_ugv_view(self) -> np.ndarray:
        """The UGV forward camera's frame now (BGR uint8)."""
        return self.renderer.render_ugv_view(self.ugv.pose)

    def ugv_in_level_frame(self) -> tuple[float, float]:
        """True R_c position (m) in the UAV's level frame (x forward, y left; origin at
        the UAV's nadir): the quantity the vision pipeline estimates."""
        from ground.core.frames import world_to_level_xy
        x, y, _ = self.uav.position
        return world_to_level_xy(self.ugv.x - x, self.ugv.y - y, self.uav.psi)

    def state(self) -> tuple[float, ...]:
        return (self.t,) + self.ugv.state() + self.uav.state()
