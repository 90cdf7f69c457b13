"""The simulated world: scenarios, both robots' dynamics and the UAV camera renderer.

Pure modules (no I/O except reading scenario files):

- ``ground.sim.scenario``: ``load_scenario(name_or_path) -> Scenario`` (TOML, built-in ``paper``).
- ``ground.sim.ugv``: ``DiffDrive``, the differential-drive UGV with wheel-speed lag.
- ``ground.sim.quad``: ``Quadcopter``, Bouabdallah's quadrotor model with an inner
  attitude/altitude/yaw controller standing in for the autopilot.
- ``ground.sim.render``: ``Renderer``, the UAV's down-looking camera and the UGV's
  forward camera.
- ``ground.sim.world``: ``World(scenario, seed)`` bundling time and both robots.
- ``ground.sim.bench``: figures for ``agc bench sim`` (dynamics real-time factor, render time).
"""
