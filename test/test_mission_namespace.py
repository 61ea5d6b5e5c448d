"""``MissionClient(namespace=...)``: every topic and service of the client under it.

Two fake vehicles in one domain, ``/uav7`` and the root, each with a latched
``controller/mode``, a ``controller/start`` service and a ``diagnostics`` status of
``hybrid_controller``: the client in ``uav7`` sees and drives only the one in ``/uav7``.
"""

import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String
from std_srvs.srv import Trigger

from uam_common.ros.qos import DIAGNOSTICS_TOPIC, LATCHED, TOPIC_QOS
from uam_sim.bringup.mission import MissionClient, MissionError


class _FakeVehicle:
    """A controller stand-in in ``namespace``: its mode, start service and readiness."""

    def __init__(self, context, namespace: str, mode: str, ready: str) -> None:
        self.node = rclpy.create_node('hybrid_controller', namespace=namespace,
                                      context=context)
        self.starts = 0
        self._mode = self.node.create_publisher(String, 'controller/mode', LATCHED)
        self._mode.publish(String(data=f'{mode}: fake'))
        self._diag = self.node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                TOPIC_QOS[DIAGNOSTICS_TOPIC])
        self._ready = ready
        self.node.create_timer(0.2, self._publish_status)
        self.node.create_service(Trigger, 'controller/start', self._on_start)
        self.label = f'{namespace} {mode}'

    def _publish_status(self) -> None:
        status = DiagnosticStatus(name=self.node.get_name(),
                                  values=[KeyValue(key='ready', value=self._ready)])
        self._diag.publish(DiagnosticArray(status=[status]))

    def _on_start(self, _request, response):
        self.starts += 1
        response.success, response.message = True, f'started {self.label}'
        return response


@pytest.fixture
def two_vehicles(rclpy_context):
    vehicles = [_FakeVehicle(rclpy_context, '/uav7', 'IDLE', 'yes'),
                _FakeVehicle(rclpy_context, '/', 'SLIDING', 'no: waiting for imu')]
    executor = SingleThreadedExecutor(context=rclpy_context)
    for v in vehicles:
        executor.add_node(v.node)
    run = [True]

    def spin():
        while run[0]:
            executor.spin_once(timeout_sec=0.01)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield vehicles
    finally:
        run[0] = False
        thread.join(5.0)
        executor.shutdown()
        for v in vehicles:
            v.node.destroy_node()


def test_client_names_resolve_under_its_namespace(ros_domain_id):
    client = MissionClient(ros_domain_id, namespace='uav7')
    try:
        node = client.node
        assert node.get_namespace() == '/uav7'
        assert node.get_fully_qualified_name() == '/uav7/mission_client'
        subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(
            'mission_client', '/uav7')}
        assert subs == {'/uav7/controller/mode', '/uav7/fcu/state', '/uav7/diagnostics'}
        clients = {s for s, _ in node.get_client_names_and_types_by_node(
            'mission_client', '/uav7')}
        assert {'/uav7/fcu/arm', '/uav7/fcu/offboard', '/uav7/controller/start',
                '/uav7/controller/abort', '/uav7/controller/teach'} <= clients
        assert all(name.startswith('/uav7/') for name in subs | clients), subs | clients
    finally:
        client.close()
    root = MissionClient(ros_domain_id, namespace='/')
    try:
        assert root.node.get_namespace() == '/'
        assert root.node.resolve_topic_name(DIAGNOSTICS_TOPIC) == '/diagnostics'
    finally:
        root.close()


def test_client_in_a_namespace_drives_only_its_vehicle(two_vehicles, ros_domain_id):
    uav7, root_vehicle = two_vehicles
    client = MissionClient(ros_domain_id, namespace='uav7')
    try:
        client.wait_until_ready(mavlink=False, nodes=('hybrid_controller',), timeout_s=60.0)
        assert client.mode == 'IDLE'                    # /uav7's, not the root's SLIDING
        assert client.readiness['hybrid_controller'][1] == 'yes'
        assert client.start(timeout_s=30.0) == 'started /uav7 IDLE'
        client.spin(0.5)
        assert [m for _, m in client.modes] == ['IDLE: fake']
        assert (uav7.starts, root_vehicle.starts) == (1, 0)
    finally:
        client.close()
    root = MissionClient(ros_domain_id)
    try:
        root.wait_until_ready(mavlink=False, nodes=(), timeout_s=60.0)      # discovery
        root.wait_for('the status of hybrid_controller',
                      lambda: 'hybrid_controller' in root.readiness, 30.0)
        with pytest.raises(MissionError, match='hybrid_controller: waiting for imu'):
            root.wait_until_ready(mavlink=False, nodes=('hybrid_controller',), timeout_s=3.0)
        assert root.mode == 'SLIDING'
        assert root.start(timeout_s=30.0) == 'started / SLIDING'
        assert (uav7.starts, root_vehicle.starts) == (1, 1)
    finally:
        root.close()
