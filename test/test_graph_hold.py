"""An operator's wait between ``fcu/offboard`` and ``controller/start`` (issue 16, DESIGN §8).

The whole graph (``uam-graph``, separate processes on an isolated domain), the short
paper_sim of test_graph.py, both autopilot flavours: arm, offboard, then 15 s of waiting
(``--wait-before-start 15``) before ``controller/start``. Nobody flies the vehicle open
loop: the autopilot's own hold flies it meanwhile (``fcu/state`` ``flying: hold``) and the
vehicle moves <= 0.3 m (ground truth); then the mission flies to DONE.
"""

import json
import math
import pathlib
import threading
import time

from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from uam_common.ros.qos import LATCHED, RELIABLE
from uam_sim.bringup.client import GraphProcess, pid_alive
from uam_sim.bringup.short_scenario import write_short_paper_sim

WAIT_S = 15.0
MAX_MOVE_M = 0.3


@pytest.fixture
def short_scenario(tmp_path) -> pathlib.Path:
    """paper_sim with a 5 cm stand-off, the start 4 cm from it and a 4 s slide."""
    return write_short_paper_sim(tmp_path)


class _Listener:
    """Ground truth and fcu/state on the graph's domain, stamped on arrival (own thread)."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('graph_hold_listener', context=self.context)
        self.odoms, self.states = [], []
        self.node.create_subscription(Odometry, 'ground_truth/odom', self._on_odom, RELIABLE)
        self.node.create_subscription(String, 'fcu/state', self._on_state, LATCHED)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_odom(self, msg) -> None:
        p = msg.pose.pose.position
        self.odoms.append((time.monotonic(), np.array([p.x, p.y, p.z])))

    def _on_state(self, msg) -> None:
        self.states.append((time.monotonic(), json.loads(msg.data)))

    def _spin(self) -> None:
        while self._run:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._run = False
        self._thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.mark.parametrize('flavour', ['px4', 'ardupilot'])
def test_a_wait_in_offboard_is_held_by_the_autopilot_then_the_mission_flies(
        short_scenario, tmp_path, flavour):
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--duration', '30',
                          '--wait-before-start', f'{WAIT_S:g}', '--set',
                          f'sim.autopilot_flavour={flavour}',
                          '--log-dir', str(tmp_path / 'logs')])
    listener = None
    try:
        listener = _Listener(graph.domain_id())
        assert graph.wait_line('waiting ', 90.0) is not None, graph.lines
        assert graph.wait_line('controller/start:', WAIT_S + 60.0) is not None, graph.lines
        # when the lines arrived (not when this test noticed them)
        t_wait, t_start = graph.line_time('waiting '), graph.line_time('controller/start:')
        code = graph.wait(90.0)
    finally:
        if listener is not None:
            listener.close()
        graph.stop()
    out = '\n'.join(graph.lines)
    assert code == 0, out
    assert not [p for p in graph.all_pids() + [graph.proc.pid] if pid_alive(p)], out
    # the wait by the graph's own clock (the lines' arrival here moves with how soon this
    # process read each: 14.998 s once at load 10-16), then the start after it
    waited = [float(line.split()[1]) for line in graph.lines if line.startswith('waited ')]
    assert waited and waited[0] >= WAIT_S, out
    assert t_start > t_wait, out
    # the wait: from the 'waiting' line to controller/start (less 0.3 s: the line follows
    # the start's answer), the ground truth stays within MAX_MOVE_M of where it began
    samples = [(t, p) for t, p in listener.odoms if t_wait <= t <= t_start - 0.3]
    # the listener covers the wait (it may sample slower than 100 Hz on a loaded machine)
    assert samples and samples[-1][0] - samples[0][0] >= WAIT_S - 1.0, len(samples)
    assert len(samples) >= 5 * WAIT_S, len(samples)
    window = [p for _, p in samples]
    moved = max(float(np.linalg.norm(p - window[0])) for p in window)
    print(f'{flavour}: moved {moved:.3f} m in {t_start - t_wait:.1f} s of waiting')
    assert moved <= MAX_MOVE_M, (moved, out)
    # fcu/state said the autopilot's hold flew, with the intent taken
    during = [s for t, s in listener.states if t_wait + 0.5 <= t <= t_start - 0.3]
    assert during and all(s['flying'] == 'hold' and s['offboard_intent']
                          and s['armed'] for s in during), during[-1:]
    hold = {'px4': 'AUTO.LOITER', 'ardupilot': 'LOITER'}[flavour]
    assert {s['mode'] for s in during} == {hold}, {s['mode'] for s in during}
    # then controller/start flies the mission to DONE, in offboard
    summary = graph.summary()
    assert [m for _, m in summary['modes']] == ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING',
                                                'RETREAT', 'DONE'], out
    flown = [s['flying'] for t, s in listener.states if t > t_start]
    assert 'offboard' in flown, flown
    assert math.isfinite(moved)
