"""The ROS side of ``uam-graph``: one :class:`Watcher` per vehicle, and the bring-up verbs.

A :class:`Watcher` is the supervisor's view of one vehicle's graph: the public
``uam_sim.bringup.MissionClient`` (mission verbs, controller / fcu state, the nodes'
readiness) plus, for the fault report, ground_truth/odom, the autopilot estimate and
contact_wrench, and the sim's set_parameters for a camera fault. :func:`bring_up` waits
for readiness, arms, switches to offboard and starts the controller of every vehicle.
"""

import json
import math
import time
from typing import Dict, List, Optional, Sequence, Tuple

from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import String
from uam_common.geometry import quat_to_rot
from uam_common.ros.qos import LATCHED, RELIABLE

from .faults import FaultReport
from .mission import MissionClient, MissionError
from .processes import GraphError, say


class Watcher:
    """The supervisor's view of the graph: a ``MissionClient`` plus the fault report's inputs.

    The mission verbs (arm, offboard, start), the controller / fcu state and the nodes'
    readiness come from the public ``uam_sim.bringup.MissionClient``; on its node this adds,
    for the fault report, ground_truth/odom, the autopilot estimate and contact_wrench, and
    the sim's set_parameters for a camera fault.
    """

    def __init__(self, domain: int, report: Optional[FaultReport] = None,
                 normal_w: Sequence[float] = (0.0, 0.0, 1.0),
                 parameter_node: Optional[str] = None, alive=None, namespace: str = '',
                 label: str = '') -> None:
        self.client = MissionClient(domain, 'uam_graph', alive, namespace=namespace)
        self.label = label          # 'uav1 ' before its lines with --vehicles
        self.client.on_mode_text = self._on_mode_text
        self.node = self.client.node
        self.report = report
        self._normal_w = tuple(float(x) for x in normal_w)
        self._q_wxyz: Optional[Tuple[float, float, float, float]] = None
        self._param_client = None
        if parameter_node:      # made now, so that it is matched long before it is used
            self._param_client = self.node.create_client(
                SetParameters, f'{parameter_node}/set_parameters')
        if report is not None:
            self.node.create_subscription(String, 'fcu/state', self._on_fcu, LATCHED)
            self.node.create_subscription(Odometry, 'ground_truth/odom', self._on_odom, RELIABLE)
            self.node.create_subscription(Odometry, 'ground_truth/autopilot_estimate',
                                          self._on_estimate, RELIABLE)
            self.node.create_subscription(WrenchStamped, 'contact_wrench', self._on_wrench,
                                          RELIABLE)

    def _on_mode_text(self, t: float, text: str) -> None:
        say(f'{self.label}mode {t:.2f} {text}')
        if self.report is not None:
            self.report.on_controller_mode(text.split(':', 1)[0].strip())

    # The client's state, under the names the supervisor and the fault schedule use.
    def now(self) -> float:
        """Return the supervisor's time (s since the client started, as the mode lines)."""
        return self.client.now()

    @property
    def modes(self) -> List[Tuple[float, str]]:
        """Return the controller/mode history ``(t, text)``."""
        return self.client.modes

    @property
    def mode_entries(self) -> Dict[str, float]:
        """Return the first entry time of each mode name."""
        return self.client.mode_entries

    @property
    def mode_since(self) -> float:
        """Return when the current mode began."""
        return self.client.mode_since

    @property
    def mode(self) -> str:
        """Return the current mode name ('' before the first message)."""
        return self.client.mode

    @property
    def fcu(self) -> Dict[str, object]:
        """Return the last fcu/state."""
        return self.client.fcu

    def spin(self, seconds: float) -> None:
        """Process callbacks for about ``seconds``."""
        self.client.spin(seconds)

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.client.close()

    def _on_fcu(self, msg) -> None:
        try:
            fcu = json.loads(msg.data)
        except ValueError:
            fcu = {}
        if isinstance(fcu, dict) and fcu.get('mode'):
            self.report.on_fcu_mode(str(fcu['mode']), bool(fcu.get('armed')))

    def _on_odom(self, msg) -> None:
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        self._q_wxyz = (o.w, o.x, o.y, o.z)
        self.report.on_position(self.now(), (p.x, p.y, p.z))

    def _on_estimate(self, msg) -> None:
        p = msg.pose.pose.position
        self.report.on_estimate(self.now(), (p.x, p.y, p.z))

    def _on_wrench(self, msg) -> None:
        f = msg.wrench.force
        normal = 0.0
        if self._q_wxyz is not None:
            r = quat_to_rot(self._q_wxyz)
            n = self._normal_w
            normal = sum(n[i] * (r[i][0] * f.x + r[i][1] * f.y + r[i][2] * f.z)
                         for i in range(3))
        st = msg.header.stamp
        self.report.on_force(self.now(), st.sec + 1e-9 * st.nanosec,
                             math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z), normal)

    def set_parameter(self, name: str, value: float):
        """Send ``set_parameters`` of the ``parameter_node`` with one double; return the future."""
        request = SetParameters.Request(parameters=[
            Parameter(name, Parameter.Type.DOUBLE, float(value)).to_parameter_msg()])
        return self._param_client.call_async(request)


def bring_up(watchers: Sequence[Watcher], nodes: Sequence[str], mavlink: bool,
             timeout_s: float, wait_s: float = 0.0, start: bool = True,
             recorder: Tuple[bool, Optional[str]] = (False, None)) -> None:
    """Wait for ``nodes`` to be ready, arm, offboard and start through the ``MissionClient``.

    Each step is done for every vehicle (``watchers``, one per vehicle) before the next, so
    that the missions start together. With ``recorder`` ``(True, topic)`` (``--bag``), each
    vehicle's recorder reads ``topic`` (None: its node is up) before anything is armed.
    Arming and offboard only with ``mavlink`` (through the bridge); ``wait_s`` seconds
    between offboard and controller/start; no controller/start without ``start``
    (``--no-start``).

    Raises:
        GraphError: when a step is refused or times out (``MissionError``'s reason).
    """
    w = watchers[0]
    try:
        for w in watchers:
            w.client.wait_until_ready(mavlink=mavlink, timeout_s=timeout_s, nodes=nodes)
            say(f'{w.label}ready {w.client.now():.2f}: every node ({", ".join(nodes)})')
        if recorder[0]:
            for w in watchers:
                what = w.client.wait_for_recorder(recorder[1], timeout_s)
                say(f'{w.label}recording {w.client.now():.2f}: bag_recorder {what}')
        if mavlink:
            for w in watchers:
                say(f'{w.label}fcu/arm: {w.client.arm(timeout_s) or "ok"}')
                say(f'{w.label}fcu/offboard: {w.client.offboard(True, timeout_s) or "ok"}')
            if wait_s > 0:     # an operator checking the vehicle: the autopilot's hold
                wait_before_start(watchers[0], wait_s)
        if not start:
            return
        for w in watchers:
            say(f'{w.label}controller/start: {w.client.start(timeout_s) or "ok"}')
    except MissionError as err:
        raise GraphError(f'{w.label}{err}') from None


def wait_before_start(watch: Watcher, wait_s: float) -> None:
    """Spin ``wait_s``; say how long it waited, by its own clock, and how far it moved.

    The distance (ground truth) only with the report.
    """
    say(f'waiting {wait_s:g} s before controller/start')
    report, t0 = watch.report, time.monotonic()
    end = t0 + wait_s
    p0, moved = None, 0.0
    while time.monotonic() < end:
        watch.spin(min(0.1, max(0.0, end - time.monotonic())))
        if report is not None and report.p_w is not None:
            p0 = p0 or report.p_w
            moved = max(moved, math.dist(p0, report.p_w))
    waited = f'waited {time.monotonic() - t0:.3f} s'
    if p0 is not None:
        say(f'{waited}: moved {moved:.3f} m (ground truth), autopilot '
            f'{watch.fcu.get("mode")} flying {watch.fcu.get("flying")}')
    else:
        say(waited)
