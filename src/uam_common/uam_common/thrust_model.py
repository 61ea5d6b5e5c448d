"""Thrust model: thrust in newtons <-> the normalised thrust [0, 1] an autopilot expects.

The autopilot's attitude/thrust interface (SET_ATTITUDE_TARGET ``thrust``) takes a
normalised collective thrust ``u`` in [0, 1]; the only calibration is ``u_hover``, the value
that holds the vehicle's weight ``m g`` (PX4 ``MPC_THR_HOVER``, ArduPilot ``MOT_THST_HOVER``).

- ``linear``: thrust proportional to ``u``: ``u = u_hover f / (m g)``.
- ``quadratic``: thrust proportional to ``u^2`` (``u`` a rotor-speed command):
  ``u = u_hover sqrt(f / (m g))``.

Values outside [0, 1] are clamped and flagged; negative or non-finite thrust gives 0.
"""

from dataclasses import dataclass
import math
from typing import Tuple

from uam_common.geometry import GRAVITY_MPS2
from uam_common.settings import MISSING, same_as, setting, validate
from uam_common.vehicle import VehicleSettings

THRUST_MODELS = ('linear', 'quadratic')


@dataclass(frozen=True)
class ThrustModel:
    """Newton <-> normalised thrust mapping, calibrated by the hover thrust.

    Attributes:
        mass_kg: vehicle mass, kg, [0.05, 100] (uam_common.vehicle).
        hover_thrust: normalised thrust that holds ``mass_kg`` at hover, (0, 1).
        model: ``'linear'`` or ``'quadratic'``.
        gravity_mps2: gravitational acceleration, m/s^2, (0, 100].

    ``mass_kg`` is the vehicle-wide value (``uam_common.vehicle``); ``model`` is the
    parameter ``thrust_model``.

    Raises:
        ConfigError: naming the field, its value and the range.
    """

    mass_kg: float = same_as(VehicleSettings, 'mass_kg', MISSING, ros=False)
    hover_thrust: float = setting(0.5, lo=0.01, hi=0.99,
                                  doc='normalised thrust at hover, 0..1 (PX4 MPC_THR_HOVER, '
                                      'ArduPilot MOT_THST_HOVER)')
    model: str = setting('quadratic', choices=THRUST_MODELS, param='thrust_model',
                         doc='linear (thrust ~ u) | quadratic (thrust ~ u^2, rotor thrust '
                             'in a speed command)')
    gravity_mps2: float = setting(GRAVITY_MPS2, lo=1e-3, hi=100.0, unit='m/s^2', ros=False,
                                  doc='gravitational acceleration')

    def __post_init__(self) -> None:
        validate(self)

    @property
    def hover_thrust_n(self) -> float:
        """Return the weight ``m g``, N."""
        return self.mass_kg * self.gravity_mps2

    @property
    def max_thrust_n(self) -> float:
        """Return the thrust at ``u = 1``, N."""
        return self.to_newton(1.0)

    def to_normalized(self, thrust_n: float) -> Tuple[float, bool]:
        """Return ``(u, clamped)``: the normalised thrust in [0, 1] for ``thrust_n`` (N).

        ``clamped`` is True when the exact value was outside [0, 1] or ``thrust_n`` was
        negative or not finite (then ``u = 0``).
        """
        f = float(thrust_n)
        if not math.isfinite(f) or f < 0.0:
            return 0.0, True
        ratio = f / self.hover_thrust_n
        u = self.hover_thrust * (ratio if self.model == 'linear' else math.sqrt(ratio))
        if u > 1.0:
            return 1.0, True
        return u, False

    def to_newton(self, u: float) -> float:
        """Return the thrust, N, produced by the normalised thrust ``u`` (clamped to [0, 1]).

        A non-finite ``u`` gives 0 N.
        """
        u = float(u)
        if not math.isfinite(u):
            return 0.0
        u = min(max(u, 0.0), 1.0)
        ratio = u / self.hover_thrust
        return self.hover_thrust_n * (ratio if self.model == 'linear' else ratio * ratio)
