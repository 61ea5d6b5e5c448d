"""The safety envelope of the commands made with the image (docs/safety.md; pure numpy).

In every mode that commands with image feedback the controller checks each command against
the envelope of ``MissionConfig``: tilt (``env_tilt_rad``), thrust (``env_thrust_frac`` of
``f_max``), commanded acceleration (``env_accel_mps2``) and its rate (``env_jerk_mps3``, on
the acceleration low-passed over ``env_filter_s``), the image error rate
(``env_speed_mps``) and the growth of ``|e|`` from its value at the mode's first image step
(``env_distance_m``). A breach that lasts ``env_time_s`` makes the controller leave the mode
(RETREAT from CONTACT / SLIDING, HANDOVER otherwise).
"""

import math
from typing import Optional

import numpy as np
from numpy.typing import NDArray

from .config import MissionConfig
from .laws import Errors


class SafetyEnvelope:
    """The envelope's state: the low-passed acceleration, ``|e|`` at entry, the breach timer.

    Attributes:
        jerk_mps3: the last rate of the low-passed commanded acceleration, m/s^3.
        e_entry_m: ``|e|`` at the mode's first checked step (None before it), m.
        breach_since_s: when the current breach began (None: inside the envelope), s.
    """

    def __init__(self) -> None:
        self._a_lp: Optional[NDArray] = None
        self.jerk_mps3 = 0.0
        self.e_entry_m: Optional[float] = None
        self.breach_since_s: Optional[float] = None

    def enter_mode(self) -> None:
        """Forget the entry error and the breach timer (a new mode begins)."""
        self.e_entry_m = None
        self.breach_since_s = None

    def breach(self, m: MissionConfig, f_max_n: float, dt_s: float, f_w: NDArray,
               accel_v: NDArray, err: Errors) -> Optional[str]:
        """Return why the command ``f_w`` (W, N) with ``accel_v`` (V) leaves the envelope.

        Advances the acceleration's low-pass by ``dt_s``; returns None inside the envelope.
        """
        a = np.asarray(accel_v, dtype=float)
        if self._a_lp is None or dt_s <= 0.0:
            self._a_lp = a.copy() if self._a_lp is None else self._a_lp
            self.jerk_mps3 = 0.0
        else:
            a_new = self._a_lp + (1.0 - math.exp(-dt_s / m.env_filter_s)) * (a - self._a_lp)
            self.jerk_mps3 = float(np.linalg.norm(a_new - self._a_lp)) / dt_s
            self._a_lp = a_new
        f_n = float(np.linalg.norm(f_w))
        tilt = math.acos(max(-1.0, min(1.0, float(f_w[2]) / f_n))) if f_n > 0.0 else 0.0
        e_n = float(np.linalg.norm(err.e))
        if self.e_entry_m is None:
            self.e_entry_m = e_n
        if tilt > m.env_tilt_rad:
            return f'commanded tilt {tilt:.2f} rad above {m.env_tilt_rad:g} rad'
        f_env = m.env_thrust_frac * f_max_n
        if f_n > f_env:
            return f'commanded thrust {f_n:.1f} N above {f_env:.1f} N'
        a_n = float(np.linalg.norm(a))
        if a_n > m.env_accel_mps2:
            return f'commanded acceleration {a_n:.2f} m/s^2 above {m.env_accel_mps2:g} m/s^2'
        v_n = float(np.linalg.norm(err.e_dot))
        if v_n > m.env_speed_mps:
            return f'image error rate {v_n:.2f} m/s above {m.env_speed_mps:g} m/s'
        if self.jerk_mps3 > m.env_jerk_mps3:
            return f'commanded acceleration rate {self.jerk_mps3:.1f} m/s^3 above ' \
                   f'{m.env_jerk_mps3:g} m/s^3'
        if e_n > self.e_entry_m + m.env_distance_m:
            return f'image error {e_n:.3f} m grew beyond {m.env_distance_m:g} m from ' \
                   f'{self.e_entry_m:.3f} m'
        return None

    def lasting_breach(self, m: MissionConfig, f_max_n: float, t_s: float, dt_s: float,
                       f_w: NDArray, accel_v: NDArray, err: Errors) -> Optional[str]:
        """Return the breach of :meth:`breach` once it has lasted ``env_time_s``, else None.

        A breach that is returned restarts the timer (the mode is left on it).
        """
        reason = self.breach(m, f_max_n, dt_s, f_w, accel_v, err)
        if reason is None:
            self.breach_since_s = None
            return None
        if self.breach_since_s is None:
            self.breach_since_s = t_s
        if t_s - self.breach_since_s < m.env_time_s:
            return None
        self.breach_since_s = None
        return reason
