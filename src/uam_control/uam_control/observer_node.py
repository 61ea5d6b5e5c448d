"""ROS 2 node ``disturbance_observer``: the sliding-mode observer (14)-(16) (DESIGN §4, §9).

Thin shell around ``uam_control.observer.DisturbanceObserver``.

Topics (relative names; RELIABLE QoS unless stated, see ``uam_common.ros.qos``):
    subscribes ``image_moments`` and ``image_moments/rate`` (geometry_msgs/Vector3Stamped,
        V): the observer steps once per (q, q_dot) pair with the same stamp, with
        ``dt`` = the stamp difference to the previous pair.
    subscribes ``cmd/force`` (geometry_msgs/Vector3Stamped, W, N): the thrust applied
        during the step (the newest command; without one younger than
        ``input_timeout_s`` the observer does not run and restarts when commands resume).
    subscribes ``contact_wrench`` (geometry_msgs/WrenchStamped, LATEST: keep last 1): force
        ON the UAM in the sensor frame (base_link rotated by ``sensor_rotation_zyx_rad``),
        converted to W with the ``imu`` attitude: ``f_e_w = R_wb R_bs f_s``; only the newest
        is used, taken from the reader at each pair (polled, ``uam_common.ros.polled``: the
        executor never wakes for the sensor's samples). Without one younger than
        ``input_timeout_s`` (node clock) the observer does not run either (a contact force
        taken as zero would become a disturbance estimate).
    subscribes ``imu`` (sensor_msgs/Imu, LATEST): attitude of base_link in W, the newest.
    subscribes ``fcu/hover_thrust`` (std_msgs/Float64, LATCHED; from the bridge): the thrust
        that held the vehicle in its autopilot's hover; the observer starts (and restarts)
        from ``d_hat = (m g - T_hover) e3`` (``uam_control.observer.hover_disturbance_w``)
        instead of 0. Without it (no bridge) it starts from 0.

The ``method`` parameter (``uam_control.baselines.MethodSettings``; ``uam-graph --method``)
chooses the estimator: ``proposed`` the sliding-mode observer, ``ref25``
the NDO of ref25 (``NonlinearDisturbanceObserver``, also started from the hover), and
``no_observer`` / ``ref23`` none: the node then publishes the hover feed-forward
``(m g - T_hover) e3`` as ``disturbance`` on every (q, q_dot) pair (0 before the bridge's
hover thrust), so every method starts from what the autopilot's hover showed, as headless.
``proposed_ff``: the sliding-mode observer with the friction model's known force added to
the measured one, ``f_e + k`` in (14) (``uam_control.friction``; the model and its ``mu_hat``
are the controller's):
    subscribes ``controller/contact_feedforward`` (geometry_msgs/Vector3Stamped, W, N,
        RELIABLE; from ``hybrid_controller``): the known part ``k`` of the contact force,
        used while stamped within ``input_timeout_s`` of the moments (else the measured
        force alone, counted in ``node.no_feedforward``).
    publishes ``disturbance`` (geometry_msgs/Vector3Stamped): d_hat in W, N, frame
        ``world``, stamp = the image_moments stamp. While no cmd/force is fresh (before
        controller/start, after a hand-over) the estimator cannot run and the node publishes
        the estimate it will start from (the hover's, 0 before it is known) on every pair:
        the controller's first command is then bumpless from the autopilot's hover, and
        ``controller/start`` waits for it.
    publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz): status
        ``disturbance_observer`` (``uam_common.ros.diagnostics.NodeDiagnostics``): input
        rates (``image_moments`` counts the (q, q_dot) pairs), disturbance rate, drop
        counters, moments latency (p50, max); ``ready``
        (``uam_common.diagnostics.READINESS``): moment pairs, imu and contact_wrench fresh
        (its output: the hover estimate until cmd/force follows controller/start).

Parameters: ``PARAMETERS``, generated from the settings: the ``ControllerConfig`` table of
``uam_control.params`` (the observer uses ``k_s``, ``lambda_``, ``k_d``, ``d_hat_limit_n``;
the gains can be changed at run time, validated and applied by ``uam_common.ros.tunable``
through ``DisturbanceObserver.retune``), the vehicle-wide ``mass_kg``,
``r_v_zyx_rad``, ``sensor_rotation_zyx_rad`` (``uam_common.vehicle``),
``ObserverNodeSettings`` (``input_timeout_s``) and ``StampSettings`` (``max_future_s``);
see ``config/disturbance_observer.yaml``.

Bad input (dropped, counted in ``node.drops[reason]``, throttled warning, never a crash):
``bad_moments``, ``bad_rate``, ``bad_force``, ``bad_wrench``, ``bad_imu`` (NaN / inf),
``future_stamp``, ``out_of_order``, ``no_attitude``; ``node.skipped`` counts steps without
a fresh command or contact force.
"""

from dataclasses import dataclass
import math
import sys
from typing import Any, Optional, Sequence

from geometry_msgs.msg import Vector3Stamped
import numpy as np
from numpy.typing import NDArray
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from uam_common.diagnostics import READINESS
from uam_common.errors import ConfigError, NodeConfigError
from uam_common.geometry import GRAVITY_MPS2, rot_zyx
from uam_common.ros import fast_msgs
from uam_common.ros.conversions import all_finite
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.inputs import DropCounter, InputCache, moment_handler
from uam_common.ros.node import declare_table, node_now_s, ParamTable, run_node, settings_table
from uam_common.ros.qos import CONTACT_FEEDFORWARD_TOPIC, LATCHED, LATEST, RELIABLE
from uam_common.ros.tunable import TunableGains
from uam_common.settings import from_params, setting
from uam_common.stamps import MomentPairs, StampGate, StampSettings
from uam_common.vehicle import vehicle_params
from uam_control.baselines import (MethodSettings, NdoConfig, NO_OBSERVER_METHODS,
                                   NonlinearDisturbanceObserver)
from uam_control.config import ControllerConfig
from uam_control.observer import DisturbanceObserver, hover_disturbance_w, ObserverConfig
from uam_control.params import (controller_config_from_params, GAIN_PARAMETERS,
                                VEHICLE_GAIN_PARAMETERS, with_tuned_gains)


@dataclass(frozen=True)
class ObserverNodeSettings:
    """The node shell's own settings (the observer's are ``ControllerConfig``'s)."""

    input_timeout_s: float = setting(0.3, lo=1e-3, hi=60.0, unit='s',
                                     doc='cmd/force older than this (vs the moments stamp) '
                                         'stops the observer')


PARAMETERS: ParamTable = settings_table(
    VEHICLE_GAIN_PARAMETERS, GAIN_PARAMETERS, vehicle_params('sensor_rotation_zyx_rad'),
    ObserverNodeSettings, StampSettings, MethodSettings)


class ObserverNode(Node):
    """The ``disturbance_observer`` node (see the module docstring).

    Raises:
        NodeConfigError: for a bad parameter (the controller config is validated).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('disturbance_observer', **kwargs)
        p = declare_table(self, PARAMETERS)
        try:
            cfg = controller_config_from_params(p)
            self.method = from_params(MethodSettings, p).method
        except ConfigError as exc:
            raise NodeConfigError(str(exc)) from None
        # the estimator of the method: the SMO, ref25's NDO, or none (the hover feed-forward)
        self.observer: Optional[Any] = None
        if self.method == 'ref25':
            self.observer = NonlinearDisturbanceObserver(NdoConfig(mass_kg=cfg.mass_kg,
                                                                   r_v=cfg.r_v))
        elif self.method not in NO_OBSERVER_METHODS:
            self.observer = DisturbanceObserver(ObserverConfig.from_controller(cfg))
        self._running = False          # the estimator has been updated since its last reset
        self._timeout_s = p['input_timeout_s']
        self._drops = DropCounter(self)
        self.drops = self._drops.counts
        self._gate = StampGate(self._drops, p['max_future_s'])
        self.diagnostics = NodeDiagnostics(self, self.drops, 'image_moments',
                                           readiness=READINESS['disturbance_observer'])
        self.inputs = InputCache(self, self._drops, self._gate,
                                 rot_zyx(*p['sensor_rotation_zyx_rad']),
                                 diagnostics=self.diagnostics)
        self._pairs = MomentPairs()
        self._t_prev: Optional[float] = None
        self.skipped = 0
        self.updates = 0
        self.initial_published = 0      # the hover estimate published while nobody commands
        self._pub = self.create_publisher(Vector3Stamped, 'disturbance', RELIABLE)
        # Inputs first: with several messages ready the executor serves them in this order.
        self.create_subscription(Imu, 'imu', self.inputs.on_imu, LATEST)
        self.inputs.subscribe_wrench(LATEST)      # polled: taken at the step (issue 20)
        self.create_subscription(Vector3Stamped, 'cmd/force', self.inputs.on_force, RELIABLE)
        self.create_subscription(Float64, 'fcu/hover_thrust', self._on_hover, LATCHED)
        self.feedforward = self.method == 'proposed_ff'   # the controller's friction model
        self.no_feedforward = 0
        if self.feedforward:
            self.create_subscription(Vector3Stamped, CONTACT_FEEDFORWARD_TOPIC,
                                     self.inputs.on_contact_feedforward, RELIABLE)
        self._mass_kg = cfg.mass_kg
        self._d0: Optional[NDArray] = None
        self.create_subscription(Vector3Stamped, 'image_moments', moment_handler(
            self, self._drops, self._gate, self._pairs, 'q', self._on_pair), RELIABLE)
        self.create_subscription(Vector3Stamped, 'image_moments/rate', moment_handler(
            self, self._drops, self._gate, self._pairs, 'rate', self._on_pair), RELIABLE)
        self.gains = TunableGains(self, p, with_tuned_gains, controller_config_from_params,
                                  self._retune)
        ff = f', adds {CONTACT_FEEDFORWARD_TOPIC} to f_e' if self.feedforward else ''
        self.get_logger().info(f'disturbance_observer: method {self.method}{ff}, k_s {cfg.k_s}, '
                               f'lambda {cfg.lambda_}, k_d {cfg.k_d}, m {cfg.mass_kg} kg')

    def _retune(self, cfg: ControllerConfig) -> None:
        """Apply accepted gains through the core (``retune`` keeps s_hat and d_o)."""
        if isinstance(self.observer, DisturbanceObserver):
            self.observer.retune(ObserverConfig.from_controller(cfg))
        self.get_logger().info(f'observer gains now k_s {cfg.k_s}, lambda {cfg.lambda_}, '
                               f'k_d {cfg.k_d}')

    def _on_hover(self, msg: Float64) -> None:
        """Take the hover thrust the autopilot flew with: the observer's initial estimate."""
        thrust_n = float(msg.data)
        if not (math.isfinite(thrust_n) and 0.0 < thrust_n < 10.0 * self._mass_kg * GRAVITY_MPS2):
            self._drops.drop('bad_hover_thrust', f'fcu/hover_thrust = {msg.data!r} N')
            return
        first = self._d0 is None
        self._d0 = hover_disturbance_w(self._mass_kg, thrust_n)
        if not self._running:
            self._reset()
        if first:
            self.get_logger().info(f'fcu/hover_thrust {thrust_n:.2f} N: {self.method} starts '
                                   f'from d_hat_z = {self._d0[2]:+.2f} N')

    def _reset(self) -> None:
        """Restart the estimator from the hover's disturbance (or 0 before it is known)."""
        self._running = False
        if self.observer is not None:
            self.observer.reset(self._d0)

    def _initial(self) -> NDArray:
        """Return the estimate the observer starts from: the hover's, 0 before it is known."""
        return np.zeros(3) if self._d0 is None else self._d0.copy()

    def _stand_by(self) -> None:
        """Skip an update (counted); a running estimator restarts from the hover's."""
        self.skipped += 1
        if self._running:
            self._reset()
        self._t_prev = None

    def _publish(self, msg: Vector3Stamped, d_hat: NDArray, update: bool = True) -> None:
        if update:
            self.updates += 1
        else:
            self.initial_published += 1
        self._pub.publish(fast_msgs.vector3_stamped(msg.header.stamp, 'world', d_hat[0],
                                                    d_hat[1], d_hat[2]))
        self.diagnostics.output('disturbance')

    def _on_pair(self, msg: Vector3Stamped, t_s: float, q: NDArray, q_dot: NDArray) -> None:
        self.diagnostics.input('image_moments', msg.header.stamp)
        if self.observer is None:          # no_observer, ref23: the hover feed-forward only
            self._publish(msg, self._initial())
            return
        force, wrench = self.inputs.force, self.inputs.wrench
        if force is None or abs(t_s - force[0]) > self._timeout_s:
            # Nobody commands (before controller/start, after a hand-over): the estimator
            # cannot run, and it publishes the estimate it will start from, the autopilot's
            # hover, so the controller's first command takes over the hold's thrust instead
            # of m g alone (seen: 14.7 N instead of 16.5 N, a 0.3 m/s sag onto the blade 5 cm
            # below when the first commands beat the first d_hat under load).
            self._stand_by()
            self._publish(msg, self._initial(), update=False)
            return
        # Both the command and the contact force must be fresh: a contact force taken as
        # zero (a respawned observer before its first wrench, a stalled sensor) would be
        # estimated as a disturbance and fed back on top of the measured one (seen: 38 N on
        # the blade after a respawn in CONTACT).
        if wrench is None or node_now_s(self) - wrench[0] > self._timeout_s:
            self._stand_by()
            return
        dt = 0.0 if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        self._running = True
        f_e = self.inputs.f_e_w()
        if self.feedforward:             # proposed_ff: the model's known part of the force
            known = self.inputs.known_w(t_s, self._timeout_s)
            if known is None:
                self.no_feedforward += 1
            else:
                f_e += known
        d_hat = self.observer.update(dt, q, q_dot, force[1], f_e)
        if not all_finite(d_hat):
            self._drops.drop('observer_diverged', f'd_hat = {d_hat.tolist()}; restarting')
            self._reset()
            return
        self._publish(msg, d_hat)


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the node until Ctrl-C; return 1 for a bad configuration."""
    return run_node(ObserverNode, 'disturbance_observer', args, (NodeConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main())
