"""The inputs of the node shells: drop counting, stamp gates and the shared input cache.

- ``DropCounter``: ``uam_common.stamps.DropTally`` warning through the node's logger;
- ``camera_info_problem``: what is wrong with a CameraInfo, or None;
- ``InputCache``: the imu, contact_wrench, cmd/force and disturbance inputs that several
  nodes share, each checked (finite, ``StampGate``) and dropped with a count otherwise
  (and ``controller/contact_feedforward``, the known part of the contact force that a
  controller flying ``proposed_ff`` publishes); ``contact_wrench`` is read when it is used
  (``subscribe_wrench``: its newest sample, never an executor wake-up of its own);
- ``moment_handler``: the ``image_moments`` / ``image_moments/rate`` callbacks that pair
  the two by stamp (``uam_common.stamps.MomentPairs``), for the observer and the controller.
"""

import math
from typing import Any, Callable, Optional, Tuple

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
from numpy.typing import NDArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Imu
from uam_common.attitude import AttitudeBuffer, wrench_force_in_w
from uam_common.geometry import quat_to_rot
from uam_common.ros import polled
from uam_common.ros.conversions import all_finite, stamp_to_sec, vector3_to_array
from uam_common.ros.diagnostics import NodeDiagnostics
from uam_common.ros.node import node_now_s
from uam_common.ros.qos import CONTACT_FEEDFORWARD_TOPIC
from uam_common.stamps import DropTally, MomentPairs, StampGate, WARN_THROTTLE_S


# the reads of ``InputCache.wrench`` within this of the last take nothing new (one step)
WRENCH_POLL_INTERVAL_S = 0.001


class DropCounter(DropTally):
    """Per-reason drop counters whose throttled warnings go to ``node``'s logger."""

    def __init__(self, node: Node, throttle_s: float = WARN_THROTTLE_S) -> None:
        super().__init__(node.get_logger().warning, throttle_s)


def camera_info_problem(msg: CameraInfo) -> Optional[str]:
    """Return why a CameraInfo cannot be used (zero or non-finite focal length), or None."""
    k = [float(v) for v in msg.k]
    if len(k) != 9 or not all(math.isfinite(v) for v in k):
        return f'K = {k} must be 9 finite numbers'
    if k[0] <= 0.0 or k[4] <= 0.0:
        return f'focal length fx = {k[0]}, fy = {k[4]} must be > 0'
    if not all(math.isfinite(float(v)) for v in msg.d):
        return f'D = {list(msg.d)} must be finite'
    return None


class InputCache:
    """The inputs several nodes share: imu, contact_wrench, cmd/force and disturbance.

    Each message is checked (finite, ``StampGate``) and dropped with a count otherwise; the
    wrench is kept in W (attitude at its stamp). ``on_attitude`` (optional) runs after every
    accepted IMU sample. With ``diagnostics`` every message received is counted there under
    its topic.

    ``contact_wrench`` comes through :meth:`subscribe_wrench`: a polled reader
    (``uam_common.ros.polled``) whose newest sample is taken whenever ``wrench`` (or
    ``f_e_w``) is read, so the node's step sees the newest force without the executor waking
    for each of the sensor's samples (100 Hz to three nodes, used at 50 Hz).
    """

    def __init__(self, node: Node, drops: DropTally, gate: StampGate, r_bs: NDArray,
                 horizon_s: float = 1.0, tolerance_s: float = 0.1,
                 on_attitude: Optional[Callable[[], None]] = None,
                 max_gap_s: float = 0.2,
                 diagnostics: Optional[NodeDiagnostics] = None) -> None:
        self._node = node
        self._drops = drops
        self._gate = gate
        self._on_attitude = on_attitude
        self._diag = diagnostics
        self.r_bs = r_bs
        self.attitude = AttitudeBuffer(horizon_s=horizon_s, tolerance_s=tolerance_s,
                                       max_gap_s=max_gap_s)
        self._wrench: Optional[Tuple[float, NDArray]] = None
        self.wrench_reader: Optional[Any] = None       # polled.subscribe's
        self.force: Optional[Tuple[float, NDArray]] = None
        self.d_hat: Optional[Tuple[float, NDArray]] = None
        self.known: Optional[Tuple[float, NDArray]] = None     # controller/contact_feedforward

    def on_imu(self, msg: Imu) -> None:
        """Buffer a finite attitude."""
        now_s = node_now_s(self._node)         # one clock read per message (issue 20)
        if self._diag is not None:
            self._diag.input('imu', msg.header.stamp, now_s)
        o = msg.orientation
        q = (o.w, o.x, o.y, o.z)                # plain floats: checked without numpy
        if not all(map(math.isfinite, q)) or math.fsum(v * v for v in q) < 1e-12:
            self._drops.drop('bad_imu', f'orientation {list(q)} is not a finite rotation')
            return
        t_s = stamp_to_sec(msg.header.stamp)
        if self._gate.accept('imu', t_s, now_s):
            self.attitude.add(t_s, q)
            if self._on_attitude is not None:
                self._on_attitude()

    def subscribe_wrench(self, qos: Any, callback: Optional[Callable[[WrenchStamped], None]]
                         = None) -> Any:
        """Read ``contact_wrench`` when ``wrench`` is read; ``callback`` (default ``on_wrench``).

        Returns the reader (``uam_common.ros.polled.subscribe``: with
        ``UAM_POLLED_READERS=0`` an ordinary subscription, nothing to poll).
        """
        self.wrench_reader = polled.subscribe(self._node, WrenchStamped, 'contact_wrench', qos,
                                              callback or self.on_wrench,
                                              diagnostics=self._diag,
                                              min_interval_s=WRENCH_POLL_INTERVAL_S)
        return self.wrench_reader

    @property
    def wrench(self) -> Optional[Tuple[float, NDArray]]:
        """Return ``(t_s, f_e_w)``, the newest accepted contact force, after taking new samples."""
        if self.wrench_reader is not None:
            self.wrench_reader.poll()
        return self._wrench

    @wrench.setter
    def wrench(self, value: Optional[Tuple[float, NDArray]]) -> None:
        self._wrench = value

    def on_wrench(self, msg: WrenchStamped) -> None:
        """Keep the newest finite contact force, converted to W."""
        now_s = node_now_s(self._node)
        if self._diag is not None:       # the sensor's rate: what the newest stands for
            reader = self.wrench_reader
            self._diag.input('contact_wrench', msg.header.stamp, now_s,
                             reader.stands_for if reader is not None else 1)
        f = vector3_to_array(msg.wrench.force)
        if not all_finite(f, vector3_to_array(msg.wrench.torque)):
            self._drops.drop('bad_wrench', f'contact_wrench force {f.tolist()} is not finite')
            return
        t_s = stamp_to_sec(msg.header.stamp)
        if not self._gate.accept('contact_wrench', t_s, now_s):
            return
        q = self.attitude.at(t_s)
        if q is None and self.attitude.latest is not None:
            q = self.attitude.latest[1]
        if q is None:
            self._drops.drop('no_attitude', 'contact_wrench before any imu sample')
            return
        self._wrench = (t_s, wrench_force_in_w(quat_to_rot(q), self.r_bs, f))

    def _vector(self, msg: Vector3Stamped, topic: str, reason: str
                ) -> Optional[Tuple[float, NDArray]]:
        """Return ``(t_s, vector)`` of a finite, in-order Vector3Stamped, else count it."""
        now_s = node_now_s(self._node)
        if self._diag is not None:
            self._diag.input(topic, msg.header.stamp, now_s)
        v = vector3_to_array(msg.vector)
        if not all_finite(v):
            self._drops.drop(reason, f'{topic} {v.tolist()} is not finite')
            return None
        t_s = stamp_to_sec(msg.header.stamp)
        return (t_s, v) if self._gate.accept(topic, t_s, now_s) else None

    def on_force(self, msg: Vector3Stamped) -> None:
        """Keep the newest finite thrust command."""
        self.force = self._vector(msg, 'cmd/force', 'bad_force') or self.force

    def on_disturbance(self, msg: Vector3Stamped) -> None:
        """Keep the newest finite disturbance estimate."""
        self.d_hat = self._vector(msg, 'disturbance', 'bad_disturbance') or self.d_hat

    def on_contact_feedforward(self, msg: Vector3Stamped) -> None:
        """Keep the newest finite known contact force (``proposed_ff``'s model part, W)."""
        self.known = self._vector(msg, CONTACT_FEEDFORWARD_TOPIC,
                                  'bad_contact_feedforward') or self.known

    def f_e_w(self) -> NDArray:
        """Return the newest contact force in W (zero before the first wrench)."""
        wrench = self.wrench
        return np.zeros(3) if wrench is None else wrench[1].copy()

    def known_w(self, t_s: float, timeout_s: float) -> Optional[NDArray]:
        """Return the known contact force stamped within ``timeout_s`` of ``t_s``, or None."""
        if self.known is None or abs(t_s - self.known[0]) > timeout_s:
            return None
        return self.known[1].copy()


def moment_handler(node: Node, drops: DropCounter, gate: StampGate, pairs: MomentPairs,
                   kind: str, on_pair) -> Any:
    """Return a callback for ``image_moments`` (kind 'q') or its rate (kind 'rate')."""
    topic = 'image_moments' if kind == 'q' else 'image_moments/rate'
    reason = 'bad_moments' if kind == 'q' else 'bad_rate'

    def callback(msg: Vector3Stamped) -> None:
        v = vector3_to_array(msg.vector)
        if not all_finite(v):
            drops.drop(reason, f'{topic} {v.tolist()} is not finite')
            return
        t_s = stamp_to_sec(msg.header.stamp)
        if not gate.accept(topic, t_s, node_now_s(node), strict=True):
            return
        pair = pairs.add(kind, t_s, v)
        if pair is not None:
            on_pair(msg, t_s, pair[0], pair[1])
    return callback
