"""Two vehicles in one domain (``uam-graph --vehicles 2 --composed``): apart, both to DONE.

The short ``paper_sim`` of test_graph.py flown by ``uav1`` and ``uav2`` at once, each its
own sim and onboard process, MAVLink port, params folder and bag. While they fly, a probe
in the domain reads the graph's connections: every endpoint of a node of ``/uav1`` is
under ``/uav1`` (besides rcl's own ``/rosout`` and ``/parameter_events``) and every
endpoint of a ``/uav1`` topic belongs to a node of ``/uav1``, so no message of one
vehicle can reach the other. Each vehicle's bag then meets fez <= 0.4 N.
"""

import pathlib
import time
from typing import Dict, Set, Tuple

import numpy as np
import pytest
import rclpy
from rclpy.signals import SignalHandlerOptions

from uam_sim.bringup.client import GraphProcess, pid_alive
from uam_sim.bringup.processes import vehicle_namespaces
from uam_sim.world.scenario import load_scenario
import yaml

NAMESPACES = ('uav1', 'uav2')
RCL_TOPICS = {'/rosout', '/parameter_events'}
VEHICLE_NODES = {'tag_detector', 'image_moments', 'disturbance_observer',
                 'hybrid_controller', 'mavlink_bridge', 'sim', 'uam_graph', 'bag_recorder'}


@pytest.fixture
def short_scenario(tmp_path, repo_root) -> pathlib.Path:
    """paper_sim with a 5 cm stand-off, the start 4 cm from it and a 4 s slide."""
    data = yaml.safe_load((repo_root / 'config/scenarios/paper_sim.yaml').read_text())
    scn = load_scenario('paper_sim')
    p_stand = scn.p_star_w(np.array([-0.1, 0.0, 0.35 + 0.05]))
    data['name'] = 'paper_sim_short'
    data['mission']['standoff_m'] = 0.05
    data['start']['p0_w'] = [float(x) for x in p_stand + np.array([0.03, -0.02, 0.03])]
    data['mission']['trajectory']['duration_s'] = 4.0
    data['duration_s'] = 30.0
    path = tmp_path / 'paper_sim_short.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_vehicle_namespaces():
    assert vehicle_namespaces('', 1) == ['']
    assert vehicle_namespaces('/uav3/', 1) == ['uav3']
    assert vehicle_namespaces('', 2) == ['uav1', 'uav2']
    assert vehicle_namespaces('fleet/r', 3) == ['fleet/r1', 'fleet/r2', 'fleet/r3']
    for ns, n in (('', 0), ('1uav', 1), ('uav-1', 1), ('a//b', 1)):
        with pytest.raises(ValueError):
            vehicle_namespaces(ns, n)


def _graph_of(node, timeout_s: float) -> Dict[Tuple[str, str], Set[str]]:
    """Return ``{(namespace, node): its topics and services}`` once every node is seen."""
    want = {(f'/{ns}', n) for ns in NAMESPACES for n in VEHICLE_NODES}
    end = time.monotonic() + timeout_s
    while True:
        seen = {(ns, name) for name, ns in node.get_node_names_and_namespaces()} & want
        if seen == want or time.monotonic() > end:
            break
        time.sleep(0.2)           # graph queries need no spinning: poll discovery
    assert seen == want, f'not discovered: {sorted(want - seen)}'
    out = {}
    for ns, name in sorted(want):
        names = set()
        for query in (node.get_publisher_names_and_types_by_node,
                      node.get_subscriber_names_and_types_by_node,
                      node.get_service_names_and_types_by_node,
                      node.get_client_names_and_types_by_node):
            names |= {t for t, _ in query(name, ns)}
        out[(ns, name)] = names
    return out


def test_two_vehicles_fly_at_once_and_never_meet(short_scenario, tmp_path):
    from uam_sim.eval.bag_eval import bag_arrays, series_from_arrays
    from uam_sim.eval.eval_cli import BAG_END_TRIM_S
    from uam_sim.eval.metrics import compute_metrics

    scn = load_scenario(str(short_scenario))
    bag = tmp_path / 'bag'
    # Two vehicles and their two simulators share this machine's 2 cores: each camera at
    # 25 Hz (the control loop stays at 50 Hz), or the four processes starve each other's
    # attitude stream (HOLD on "attitude data stale" in a fresh-clone run at 50 Hz).
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--vehicles', '2',
                          '--composed', '--duration', '30', '--bag', str(bag),
                          '--camera-rate-hz', '25', '--log-dir', str(tmp_path / 'logs')])
    context = rclpy.Context()
    try:
        rclpy.init(context=context, domain_id=graph.domain_id(),
                   signal_handler_options=SignalHandlerOptions.NO)
        probe = rclpy.create_node('graph_test_probe', context=context)
        # every node is up once the supervisor saw both vehicles ready; they fly after it
        assert graph.wait_line('uav2 ready', 150.0), '\n'.join(graph.lines)
        nodes = _graph_of(probe, 30.0)
        topics = {t for t, _ in probe.get_topic_names_and_types()}
        endpoints = {t: [(i.node_namespace, i.node_name) for i in
                         probe.get_publishers_info_by_topic(t)
                         + probe.get_subscriptions_info_by_topic(t)] for t in topics}
        probe.destroy_node()
        code = graph.wait(150.0)
    finally:
        context.try_shutdown()
        graph.stop()
    out = '\n'.join(graph.lines)
    logs = ''.join(f'\n== {p}\n' + p.read_text(errors='replace')[-1500:]
                   for p in sorted((tmp_path / 'logs').rglob('*.log')))
    assert code == 0, out + logs
    # Every node of a vehicle talks only under its namespace.
    for (ns, name), names in nodes.items():
        stray = sorted(n for n in names - RCL_TOPICS if not n.startswith(ns + '/'))
        assert not stray, (ns, name, stray)
        assert len(names) > len(RCL_TOPICS), (ns, name, names)
    # Every endpoint of a vehicle's topic belongs to that vehicle's nodes.
    for ns in NAMESPACES:
        mine = [t for t in topics if t.startswith(f'/{ns}/')]
        assert f'/{ns}/diagnostics' in mine and f'/{ns}/tf_static' in mine, mine
        for t in mine:
            strangers = [e for e in endpoints[t] if e[0] != f'/{ns}']
            assert not strangers, (t, strangers)
    assert {t.replace('/uav1/', '/uav2/', 1) for t in topics if t.startswith('/uav1/')} == \
        {t for t in topics if t.startswith('/uav2/')}
    assert not [t for t in topics - RCL_TOPICS if not t.startswith(('/uav1/', '/uav2/'))]
    # Both missions done; one summary row per vehicle, ports and bags apart.
    summary = graph.summary()
    rows = summary['vehicles']
    assert [r['namespace'] for r in rows] == list(NAMESPACES)
    assert summary['final_mode'] == 'DONE', out
    for row in rows:
        assert [m for _, m in row['modes']][:4] == ['IDLE', 'POSITIONING', 'CONTACT',
                                                    'SLIDING'], (row, out)
        assert row['final_mode'] == 'DONE', (row, out)
    assert rows[0]['mavlink_port'] != rows[1]['mavlink_port']
    assert len(summary['pids']) == 6          # per vehicle: sim, onboard, recorder
    assert not [p for p in graph.all_pids() + [graph.proc.pid] if pid_alive(p)]
    fez = {}
    for ns, row in zip(NAMESPACES, rows):
        assert row['bag'] == str(bag / ns)
        arrays, _ = bag_arrays(row['bag'], scn)     # read under /uavN
        m = compute_metrics(series_from_arrays(arrays, scn), end_trim_s=BAG_END_TRIM_S)
        fez[ns] = m['fez_n']['rmse']
    # One vehicle of this scenario, unloaded: fez 0.21 N (uam-eval --bag).
    assert all(v <= 0.4 for v in fez.values()), (fez, out)
