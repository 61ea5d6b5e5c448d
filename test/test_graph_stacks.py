"""The whole graph on the other drone stacks: ``uam-graph --stack px4`` and ``--stack mavros``.

The short ``paper_sim`` of test_graph.py flown through ``px4_bridge`` over the PX4 uXRCE-DDS
stand-in (px4_msgs, PX4's QoS and versioned topic names) and through ``mavros_bridge`` over
the MAVROS stand-in, both front-ends of the one simulated autopilot. ``MissionClient`` is the
same; the run must reach DONE, slide within 1 N of h*, and the bridge's ``fcu/state`` must
show the stack's own counters with nothing dropped as bad input.
"""

import json

import pytest
from std_msgs.msg import String

from test_graph import (_Listener, _window, check_sliding_force, short_scenario,  # noqa: F401
                        sliding_forces)
from uam_common.ros.qos import LATCHED
from uam_sim.bringup.client import GraphProcess, pid_alive
from uam_sim.world.scenario import load_scenario

WALL_LIMIT_S = 75.0
BRIDGE = {'px4': ('px4_bridge', 'rx_status'), 'mavros': ('mavros_bridge', 'rx_state')}


@pytest.mark.parametrize('stack', sorted(BRIDGE))
def test_graph_flies_the_short_scenario_on_the_stack(stack, short_scenario,  # noqa: F811
                                                     tmp_path):
    scn = load_scenario(str(short_scenario))
    h_star = float(scn.controller['h_star'][2])
    bridge, rx_key = BRIDGE[stack]
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--duration', '30',
                          '--stack', stack, '--log-dir', str(tmp_path / 'logs')])
    listener = None
    states = []
    try:
        listener = _Listener(graph.domain_id())
        listener.node.create_subscription(
            String, 'fcu/state', lambda m: states.append(json.loads(m.data)), LATCHED)
        code = graph.wait(WALL_LIMIT_S)
    finally:
        if listener is not None:
            listener.close()
        graph.stop()
    out = '\n'.join(graph.lines)
    logs = ''.join(f'\n== {p.name}\n' + p.read_text(errors='replace')[-1500:]
                   for p in sorted((tmp_path / 'logs').glob('*.log')))
    assert code == 0, out + logs
    pids = graph.pids()
    assert bridge in pids and 'mavlink_bridge' not in pids
    assert not [n for n, pid in pids.items() if pid_alive(pid)]
    names = [m for _, m in listener.modes]
    assert names[:4] == ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING'], (names, out)
    assert 'DONE' in names, (names, out)
    # the bridge of this stack flew it: offboard while sliding, its own counters, no bad input
    assert any(s['flying'] == 'offboard' and s['mode'] == 'OFFBOARD' for s in states)
    last = states[-1]['counters']
    assert last[rx_key] > 0 and last['rx_corrupt'] == 0 and last['rx_stale'] == 0, last
    assert last['rx_flood'] == 0 and last['bad_commands'] == 0, last
    # while sliding: the force on the blade within 1 N of h* (as test_graph.py)
    t_a, t_b = _window(listener.modes, 'SLIDING')
    check_sliding_force(*sliding_forces(listener, scn.R_v, t_a + 0.5, t_b - 0.3), h_star)
