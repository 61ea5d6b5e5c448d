"""The simulated world: plant, camera, disturbances, autopilot and hold, scenarios, sim node."""
