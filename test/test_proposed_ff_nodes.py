"""proposed_ff in the nodes: the controller owns the friction model, the observer adds it.

With a single-axis (normal) sensor the friction on the tool is not measured. A vehicle at
rest in contact, pushed by 5 N and held against 0.5 N of friction it does not measure,
sliding in the reference along q*_x: the ``hybrid_controller`` flying ``proposed_ff``
publishes the model's friction on ``controller/contact_feedforward`` and the
``disturbance_observer`` takes ``f_e + f_mu``, so its estimate is the residual (zero here);
``proposed`` estimates the friction as a disturbance.
"""

import math

from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_control_nodes import Harness, M_KG, R_V

from uam_common.dynamics import image_acceleration
from uam_common.geometry import E3, GRAVITY_MPS2
from uam_common.ros.conversions import vector3_to_array
from uam_common.ros.qos import CONTACT_FEEDFORWARD_TOPIC
from uam_control.controller_node import ControllerNode
from uam_control.friction import ContactFeedforward, FrictionConfig
from uam_control.observer_node import ObserverNode
from uam_perception.image_moments_node import ImageMomentsNode

Q_STAR_DOT = np.array([0.05, 0.0, 0.0])     # sliding along x_v = -Y_w: the UAM moves +Y_w
NORMAL_N = 5.0
MU = 0.1
# the friction on the UAM opposes its motion (-Y_w); the sensor (level, along the tool =
# +Z_w, the surface normal for paper_sim's blade below) reads only the normal force
F_MU_W = np.array([0.0, -MU * NORMAL_N * math.tanh(0.05 / 0.005), 0.0])
F_SENSOR_S = np.array([0.0, 0.0, NORMAL_N])


def _method(name):
    return Parameter('method', value=name)


def _hold_at_rest(h, n=120, dt=0.04):
    """Feed the UAM at rest in contact: f + f_e (+ friction) = m g e3; return d_hat msgs."""
    f_w = M_KG * GRAVITY_MPS2 * E3 - (NORMAL_N * E3 + F_MU_W)
    q = np.array([0.01, -0.02, 0.35])
    start = len(h.got['disturbance'])
    t0 = h.now_s() - n * dt - 0.3
    for k in range(n):
        t = t0 + k * dt
        h.publish_vec('cmd/force', f_w, t)
        h.publish_pair(q, np.zeros(3), t)
        done = h.node.updates + h.node.skipped
        assert h.spin_until(lambda: h.node.updates + h.node.skipped > done, 1.0)
    assert h.spin_until(lambda: len(h.got['disturbance']) >= start + n - 5, 1.0)
    return [vector3_to_array(m.vector) for m in h.got['disturbance'][start:]]


def test_the_observer_takes_the_controllers_friction_model(rclpy_context, monkeypatch):
    ctrl = ControllerNode(context=rclpy_context, parameter_overrides=[
        _method('proposed_ff'), Parameter('friction.mu0', value=MU),
        Parameter('friction.sensor_axes', value='normal')])
    # The mode machine stays in IDLE here: the model is told it slides along Q_STAR_DOT, as
    # every SLIDING step tells it (the mode machine's own SLIDING is the closed loop's test).
    monkeypatch.setattr(ctrl.friction, 'stepped', lambda q_star_dot, mode: ContactFeedforward
                        .stepped(ctrl.friction, Q_STAR_DOT, 'SLIDING'))
    obs = ObserverNode(context=rclpy_context, parameter_overrides=[_method('proposed_ff')])
    assert obs.feedforward
    h = Harness(rclpy_context, obs)
    h.executor.add_node(ctrl)
    h.f_s = F_SENSOR_S
    h.collect('disturbance', Vector3Stamped)
    h.collect(CONTACT_FEEDFORWARD_TOPIC, Vector3Stamped)
    h.wait_matched()
    # the controller's contact force too (the harness waits for the observer's only): a
    # controller stepping before its first wrench models no normal force, hence no friction,
    # the observer estimates the friction for those steps and mu_hat adapts to it (seen:
    # 0.1022 when the controller's first three steps came before its reader matched)
    assert h.spin_until(lambda: ctrl.inputs.wrench is not None
                        and ctrl.inputs.attitude.latest is not None)
    try:
        d_hat = _hold_at_rest(h)
        known = [vector3_to_array(m.vector) for m in h.got[CONTACT_FEEDFORWARD_TOPIC]]
        assert len(known) > 100
        # the controller's model: mu0 N against the reference motion, nothing else (level)
        np.testing.assert_allclose(known[-1], F_MU_W, atol=2e-3)
        assert h.got[CONTACT_FEEDFORWARD_TOPIC][-1].header.frame_id == 'world'
        # the observer adds it: nothing is left to estimate ...
        np.testing.assert_allclose(d_hat[-1], np.zeros(3), atol=0.02)
        assert obs.no_feedforward <= 2          # (the first pair may beat the first model)
        assert ctrl.friction.model.mu_hat == pytest.approx(MU, abs=2e-3)
    finally:
        h.executor.remove_node(ctrl)
        ctrl.destroy_node()
        h.close()


def test_proposed_estimates_the_unmeasured_friction_as_a_disturbance(rclpy_context):
    """The contrast: without the model the same inputs give d_hat = the friction."""
    obs = ObserverNode(context=rclpy_context, parameter_overrides=[_method('proposed')])
    assert not obs.feedforward
    h = Harness(rclpy_context, obs)
    h.f_s = F_SENSOR_S
    h.collect('disturbance', Vector3Stamped)
    h.wait_matched()
    try:
        d_hat = _hold_at_rest(h)
        np.testing.assert_allclose(d_hat[-1], F_MU_W, atol=0.02)
    finally:
        h.close()


def test_image_moments_adds_the_known_force_to_its_model_input(rclpy_context):
    node = ImageMomentsNode(context=rclpy_context)
    try:
        t = 100.0
        f_w = np.array([0.0, 0.5, M_KG * GRAVITY_MPS2 - NORMAL_N])
        node.inputs.force = (t, f_w)
        node.inputs.wrench = (t, NORMAL_N * E3)
        plain = node.model_acceleration(t)
        np.testing.assert_allclose(plain, image_acceleration(R_V, M_KG, f_w, NORMAL_N * E3,
                                                             np.zeros(3)))
        node.inputs.known = (t - 0.02, F_MU_W)      # the controller's previous step
        np.testing.assert_allclose(node.model_acceleration(t), image_acceleration(
            R_V, M_KG, f_w, NORMAL_N * E3 + F_MU_W, np.zeros(3)))
        node.inputs.known = (t - 1.0, F_MU_W)       # stale: left out
        np.testing.assert_allclose(node.model_acceleration(t), plain)
    finally:
        node.destroy_node()


def test_contact_feedforward_takes_the_previous_steps_reference_and_mode():
    """The core both loops fly: a step uses the q*_dot and mode the step before produced."""
    ff = ContactFeedforward(FrictionConfig(mu0=MU, k_mu=0.0), R_V)
    f_meas = NORMAL_N * E3
    f, known = ff.contact_force_w(f_meas, None, 0.02)          # nothing stepped yet
    np.testing.assert_allclose(known, np.zeros(3), atol=1e-12)
    ff.stepped(Q_STAR_DOT, 'CONTACT')
    np.testing.assert_allclose(ff.contact_force_w(f_meas, None, 0.02)[1], np.zeros(3),
                               atol=1e-12)                     # not sliding: no friction
    ff.stepped(Q_STAR_DOT, 'SLIDING')
    f, known = ff.contact_force_w(f_meas, None, 0.02)
    np.testing.assert_allclose(known, F_MU_W, atol=1e-9)
    np.testing.assert_allclose(f, f_meas + F_MU_W, atol=1e-9)
