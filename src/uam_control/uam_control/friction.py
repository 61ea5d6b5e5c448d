"""Friction as a known force: the ``proposed_ff`` variant (DESIGN §13; beyond the paper).

Pure numpy, no ROS. While sliding, the tool's Coulomb friction is the largest disturbance
the paper's observer has to find (0.5 N RMS at mu = 0.1 and 5 N, ten times the injected
disturbance), and a single-axis (normal) force sensor does not measure it. Its model needs
only what the controller already has: the normal force ``h_z`` (the sensor) and the
reference sliding velocity, ``v* = -R_v q*_dot`` in W (from (9)); the friction on the UAM
opposes the tool's motion::

    f_mu = -mu_hat h_z tanh(|v*_t| / v_eps) v*_t / |v*_t|      (W; v*_t: v* in the surface)

``f_mu`` enters the observer's prediction (14) and the laws (26), (38) as a known part of
the contact force, ``f_e + f_mu`` in place of ``f_e``, so the observer is left with the
residual. ``mu_hat`` starts at ``mu0`` (the surface's coefficient as the operator knows
it) and adapts online from the part of ``d_hat`` along the friction direction::

    mu_hat_dot = k_mu (-d_hat . u) / h_z,   u = v*_t / |v*_t|,  mu_hat in [0, mu_max]

(a residual force opposing the motion means more friction than modelled). It adapts only
while ``h_z >= h_adapt_n`` (1 N: at Task A's 0.5 N the residual over ``h_z`` is mostly its
0.1 N disturbance, and the estimate wandered to the bound) and ``|v*_t| >= v_min_mps``;
``f_mu = 0`` below ``h_min_n``. ``k_mu`` = 0.2 1/s: on paper_sim (3 seeds, normal sensor)
0, 0.2, 0.5 and 1 gave qy 1.86, 0.67, 0.73, 0.80 cm.

A single-axis sensor reads along the tool, the surface normal only while level: the normal
force is reconstructed along the surface normal
(:meth:`FrictionFeedforward.contact_force_w`), which took qy from 1.28 to 0.73 cm on the
same runs. With a three-axis sensor the friction is already in
``f_e``: the model is then off (``sensor_axes = 'xyz'``) and ``proposed_ff`` is ``proposed``.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.modes import Mode
from uam_common.settings import setting, validate


@dataclass(frozen=True)
class FrictionConfig:
    """Settings of the friction model (module doc).

    The ``hybrid_controller`` node declares them as ``friction.<field>`` (read-only: the
    node flying ``proposed_ff`` owns the model, see :class:`ContactFeedforward`).
    """

    mu0: float = setting(0.1, lo=0.0, hi=2.0, doc='initial friction coefficient mu_hat',
                         param='friction.mu0')
    k_mu: float = setting(0.2, lo=0.0, hi=100.0, unit='1/s',
                          doc='adaptation gain of mu_hat (0: fixed mu0)', param='friction.k_mu')
    mu_max: float = setting(1.0, lo=1e-6, hi=2.0, doc='largest mu_hat', param='friction.mu_max')
    v_eps_mps: float = setting(0.005, lo=1e-6, hi=1.0, unit='m/s',
                               doc='regularisation speed of the friction direction',
                               param='friction.v_eps_mps')
    v_min_mps: float = setting(0.01, lo=0.0, hi=1.0, unit='m/s',
                               doc='least reference speed for the adaptation',
                               param='friction.v_min_mps')
    h_min_n: float = setting(0.2, lo=0.0, hi=100.0, unit='N',
                             doc='least normal force for the model', param='friction.h_min_n')
    h_adapt_n: float = setting(1.0, lo=0.0, hi=100.0, unit='N',
                               doc='least normal force for the adaptation (below it the '
                                   "residual over h_z is mostly the disturbance's)",
                               param='friction.h_adapt_n')
    sensor_axes: str = setting('normal', choices=('xyz', 'normal'),
                               doc='the force sensor: normal (the model acts) or xyz (off)',
                               param='friction.sensor_axes')

    def __post_init__(self) -> None:
        validate(self)


class FrictionFeedforward:
    """The friction model and its adaptation (module doc).

    Args:
        config: the settings.
        r_v: virtual camera attitude ``R_v`` (3x3); ``z_v`` is the surface normal into it.
    """

    def __init__(self, config: FrictionConfig, r_v: NDArray) -> None:
        self.config = config
        self.r_v = np.asarray(r_v, dtype=float)
        self.mu_hat = float(config.mu0)

    def contact_force_w(self, f_e_w: NDArray, q_star_dot: Optional[NDArray], sliding: bool,
                        d_hat_w: Optional[NDArray] = None, dt_s: float = 0.0) -> NDArray:
        """Return the contact force the laws and the observer take: measured + modelled, W, N.

        With a ``normal`` sensor the reading lies along the tool, which is the surface normal
        only while the vehicle is level: tilted by theta, it is ``N cos(theta)`` along the
        tool, and ``-f_e`` in the laws would push sideways by ``N sin(theta)`` (0.09 N at 1
        degree and 5 N). The normal force is taken as ``N = |f| / cos(theta)`` along the
        surface normal ``-z_v`` (``cos`` floored at 0.5), and the friction model is added.
        With an ``xyz`` sensor the reading is returned as it is.
        """
        f = np.asarray(f_e_w, dtype=float)
        if self.config.sensor_axes == 'xyz':
            return f
        n = -self.r_v[:, 2]                       # the surface pushes the UAM along -z_v
        mag = float(np.linalg.norm(f))
        if mag < 1e-9:
            return f
        cos_t = float(f @ n) / mag
        if cos_t <= 0.0:
            return f                              # not a push from the surface: leave it
        normal_n = mag / max(cos_t, 0.5)
        return normal_n * n + self.force_w(normal_n, q_star_dot, sliding, d_hat_w, dt_s)

    def force_w(self, h_z_n: float, q_star_dot: Optional[NDArray], sliding: bool,
                d_hat_w: Optional[NDArray] = None, dt_s: float = 0.0) -> NDArray:
        """Return ``f_mu`` in W, N, and adapt ``mu_hat`` by ``dt_s`` with ``d_hat_w``.

        Args:
            h_z_n: the measured normal force the tool applies, N.
            q_star_dot: the reference's rate, m/s (V), or None (no reference: no force).
            sliding: True in SLIDING (the only mode the model acts in).
            d_hat_w: the observer's estimate, N (W), for the adaptation; None = none.
            dt_s: time since the last call, s.
        """
        c = self.config
        if c.sensor_axes == 'xyz' or not sliding or q_star_dot is None or h_z_n < c.h_min_n:
            return np.zeros(3)
        qd = np.asarray(q_star_dot, dtype=float).copy()
        qd[2] = 0.0                                        # along the surface only
        v_t = -(self.r_v @ qd)
        speed = float(np.linalg.norm(v_t))
        if speed < 1e-9:
            return np.zeros(3)
        u = v_t / speed
        if d_hat_w is not None and dt_s > 0.0 and speed >= c.v_min_mps and c.k_mu > 0.0 \
                and h_z_n >= c.h_adapt_n:
            residual = -float(np.asarray(d_hat_w, dtype=float) @ u)
            self.mu_hat = min(c.mu_max, max(0.0, self.mu_hat + c.k_mu * residual / h_z_n
                                            * dt_s))
        return -self.mu_hat * h_z_n * math.tanh(speed / c.v_eps_mps) * u


class ContactFeedforward:
    """``proposed_ff`` step by step: the contact force of a control step and the known part.

    One owner of :class:`FrictionFeedforward` and its ``mu_hat`` per loop: the headless
    runner, or in the graph the ``hybrid_controller`` node (it has ``q*_dot``, the mode and,
    through ``disturbance``, ``d_hat``). A step takes the reference rate and the mode of the
    step before (:meth:`stepped`), as the laws only know them after stepping. The known part
    (:meth:`contact_force_w`'s second value, ``f_model - f_e``: the friction ``f_mu`` plus,
    with a normal sensor, the reading put back onto the surface normal) is what the graph's
    controller publishes as ``controller/contact_feedforward`` for the observer and the rate
    estimator to add to their measured ``f_e``.

    Args:
        config: the friction model's settings.
        r_v: virtual camera attitude ``R_v`` (3x3).
    """

    def __init__(self, config: FrictionConfig, r_v: NDArray) -> None:
        self.model = FrictionFeedforward(config, r_v)
        self.q_star_dot: Optional[NDArray] = None
        self.sliding = False

    def contact_force_w(self, f_e_w: NDArray, d_hat_w: Optional[NDArray], dt_s: float
                        ) -> Tuple[NDArray, NDArray]:
        """Return ``(f_model_w, known_w)``: the contact force the step takes, and its model part.

        Args:
            f_e_w: the measured contact force on the UAM, N (W).
            d_hat_w: the newest disturbance estimate, N (W), for the adaptation (None: none).
            dt_s: time since the previous step, s (0: no adaptation).
        """
        f = np.asarray(f_e_w, dtype=float)
        out = self.model.contact_force_w(f, self.q_star_dot, self.sliding, d_hat_w, dt_s)
        return out, out - f

    def stepped(self, q_star_dot: Optional[NDArray], mode: str) -> None:
        """Take the reference rate (V, m/s; None: none) and the mode a step produced."""
        self.q_star_dot = q_star_dot
        self.sliding = mode == Mode.SLIDING
