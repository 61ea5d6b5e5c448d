"""A minimal plant of the image dynamics (11) with a spring surface, for the core tests.

The state is ``(q, q_dot)`` in V; the surface sits at depth ``z_surface_m`` along z_v,
so the tool touches it when ``q_z <= z_surface_m`` (a spring-damper that only pushes).
The measured signals reach the controller ``delay_steps`` control periods late.
"""

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np
from uam_common.dynamics import image_acceleration


@dataclass
class Plant11:
    """Integrates (11) with ``substeps`` Euler steps per control period."""

    r_v: np.ndarray
    mass_kg: float
    q: np.ndarray
    q_dot: np.ndarray = field(default_factory=lambda: np.zeros(3))
    z_surface_m: Optional[float] = None
    stiffness_n_per_m: float = 1000.0
    damping_ns_per_m: float = 20.0
    substeps: int = 20

    def contact_force_w(self) -> np.ndarray:
        """Return the contact force on the UAM in W (zero off the surface)."""
        if self.z_surface_m is None:
            return np.zeros(3)
        pen = self.z_surface_m - self.q[2]
        if pen <= 0.0:
            return np.zeros(3)
        h_z = max(0.0, self.stiffness_n_per_m * pen - self.damping_ns_per_m * self.q_dot[2])
        return -self.r_v @ np.array([0.0, 0.0, h_z])

    def advance(self, dt_s: float, f_w: np.ndarray, d_w: np.ndarray) -> None:
        """Advance by ``dt_s`` under the thrust vector ``f_w`` and disturbance ``d_w`` (W)."""
        h = dt_s / self.substeps
        for _ in range(self.substeps):
            qdd = image_acceleration(self.r_v, self.mass_kg, f_w, self.contact_force_w(), d_w)
            self.q_dot = self.q_dot + h * qdd
            self.q = self.q + h * self.q_dot


@dataclass
class Delay:
    """A FIFO that returns what was pushed ``steps`` calls ago (the first value until then)."""

    steps: int
    buf: List = field(default_factory=list)

    def __call__(self, value):
        """Push ``value`` and return the delayed one."""
        self.buf.append(value)
        if len(self.buf) > self.steps + 1:
            self.buf.pop(0)
        return self.buf[0]
