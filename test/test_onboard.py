"""``onboard``: the vehicle-side nodes in one process, and ``uam-graph --composed`` (issue 12).

1. The components are installed entry points that load the five node classes by name.
2. The same five nodes as separate processes and as one ``onboard`` process, each layout on
   its own domain, both with a per-node remap and parameter: the graph (node names, their
   topics, services and parameter names) is the same, a parameter set reaches the node
   (``ros2 param set``) and a read-only one is refused in both.
3. The composed graph flies the whole ``paper_sim`` through DONE beside a busy loop on the
   vehicle's core (the vehicle side, under SCHED_FIFO, and the loop pinned to CPU 0, the
   sim and the recorder to CPU 1), and
   its bag meets the RMSE bounds of the separate graph under load (test_graph.py).
"""

import os
import signal
import subprocess
import time

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from uam_common.ros.components import ComponentError, load_component
from uam_common.ros.local_delivery import SHARED_SUFFIX
from uam_common.ros.onboard import ONBOARD_COMPONENTS
from uam_sim.bringup.client import GraphProcess, pid_alive
from uam_sim.bringup.processes import pick_free_domain
from uam_sim.world.scenario import load_scenario

EXECUTABLES = {'tag_detector': 'tag_detector', 'image_moments': 'image_moments',
               'disturbance_observer': 'disturbance_observer',
               'hybrid_controller': 'hybrid_controller', 'mavlink_bridge': 'mavlink_bridge'}
REMAP = ('image_moments', '-r', 'image_moments:=moments_remapped')
STARTUP_S = 45.0


def test_components_load_the_node_classes_by_name():
    from rclpy.node import Node

    for name in ONBOARD_COMPONENTS:
        cls = load_component(name)
        assert issubclass(cls, Node), name
    assert load_component('image_moments').__name__ == 'ImageMomentsNode'
    with pytest.raises(ComponentError, match="'nobody' is not installed.*tag_detector"):
        load_component('nobody')


def test_onboard_lists_each_node_with_its_own_arguments(venv_bin, repo_root):
    out = subprocess.run([str(venv_bin / 'onboard'), '--list', '--node-args',
                          'image_moments=-r image_moments:=m -p focal_px:=600.0'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(': ', 1) for line in out.stdout.splitlines())
    assert list(lines) == list(ONBOARD_COMPONENTS)
    for name, args in lines.items():
        assert args.startswith('--ros-args --params-file '), args
        assert f'{repo_root}/config/vehicle.yaml' in args and f'config/{name}.yaml' in args
    assert lines['image_moments'].endswith('-r image_moments:=m -p focal_px:=600.0')
    assert ' -r ' not in lines['tag_detector']
    bad = subprocess.run([str(venv_bin / 'onboard'), '--components', 'tag_detector,nobody'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "'nobody' is not installed" in bad.stderr, bad.stderr
    usage = subprocess.run([str(venv_bin / 'onboard'), '--node-args', 'sim=-r a:=b'],
                           capture_output=True, text=True, timeout=60)
    assert usage.returncode == 2 and 'not one of the components' in usage.stderr


class _Probe:
    """A node on one domain that reads the graph and calls the parameter services."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('onboard_test_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients = {}

    def spin_until(self, cond, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return cond()

    def client(self, srv, name: str):
        if name not in self._clients:
            self._clients[name] = self.node.create_client(srv, name)
        return self._clients[name]

    def call(self, srv, name: str, request, timeout_s: float = 10.0):
        client = self.client(srv, name)
        assert self.spin_until(client.service_is_ready, timeout_s), f'{name} not ready'
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout_s), f'{name}: no answer'
        return future.result()

    def ready(self, names) -> bool:
        """Return True once every node is visible with its list_parameters service."""
        if not set(names) <= set(self.node.get_node_names()):
            return False
        return all(self.client(ListParameters, f'/{n}/list_parameters').service_is_ready()
                   for n in names)

    def layout(self, names):
        """Return ``{node: (publishers, subscriptions, services, parameter names)}``."""
        out = {}
        for n in names:
            def topics(items):
                return sorted((t, tuple(k)) for t, k in items)
            pubs = topics(self.node.get_publisher_names_and_types_by_node(n, '/'))
            subs = topics(self.node.get_subscriber_names_and_types_by_node(n, '/'))
            srvs = topics(self.node.get_service_names_and_types_by_node(n, '/'))
            params = sorted(self.call(ListParameters, f'/{n}/list_parameters',
                                      ListParameters.Request()).result.names)
            out[n] = (pubs, subs, srvs, params)
        return out

    def settled_layout(self, names, timeout_s: float):
        """Return :meth:`layout` once two readings a second apart agree (or at the timeout).

        Each node's endpoints reach the graph by discovery, after its name and services: on
        a loaded machine the first reading can miss some.
        """
        end = time.monotonic() + timeout_s
        last = self.layout(names)
        while time.monotonic() < end:
            self.spin_until(lambda: False, 1.0)
            now = self.layout(names)
            if now == last:
                break
            last = now
        return last

    def set_double(self, node: str, name: str, value: float):
        request = SetParameters.Request(parameters=[
            Parameter(name, Parameter.Type.DOUBLE, value).to_parameter_msg()])
        return self.call(SetParameters, f'/{node}/set_parameters', request).results[0]

    def get(self, node: str, name: str):
        values = self.call(GetParameters, f'/{node}/get_parameters',
                           GetParameters.Request(names=[name])).values
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=values[0])).value

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def _start(argv, domain: int, log) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def _stop(procs) -> list:
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    codes = []
    for proc in procs:
        try:
            codes.append(proc.wait(20.0))
        except subprocess.TimeoutExpired:
            proc.kill()
            codes.append(proc.wait(5.0))
    return codes


def _layout_of(domain, procs, names, timeout_s=STARTUP_S):
    probe = _Probe(domain)
    try:
        ok = probe.spin_until(lambda: probe.ready(names), timeout_s)
        assert ok, ('nodes not up', probe.node.get_node_names(),
                    [p.poll() for p in procs])
        layout = probe.settled_layout(names, timeout_s)
        # a tunable gain is validated and applied; a read-only value is refused
        accepted = probe.set_double('hybrid_controller', 'k_c', 1.7)
        refused = probe.set_double('image_moments', 'focal_px', 600.0)
        k_c = probe.get('hybrid_controller', 'k_c')
        return layout, (accepted.successful, refused.successful, k_c)
    finally:
        probe.close()


def test_composed_nodes_match_the_separate_ones(venv_bin, repo_root, ros_domain_id,
                                                free_udp_port, tmp_path):
    """Node names, topics, services, parameter names and parameter sets, both layouts."""
    cfg = repo_root / 'config'
    names = list(ONBOARD_COMPONENTS)
    port = free_udp_port()
    fcu = ('mavlink_bridge', '-p', f'fcu_url:=udpin:127.0.0.1:{port}')
    own = {REMAP[0]: list(REMAP[1:]), fcu[0]: list(fcu[1:])}
    # separate: one process per node, as ros2 run with the same files
    logs = open(tmp_path / 'separate.log', 'wb')
    procs = [_start([str(venv_bin / EXECUTABLES[n]), '--ros-args', '--params-file',
                     str(cfg / 'vehicle.yaml'), '--params-file', str(cfg / f'{n}.yaml'),
                     *own.get(n, [])], ros_domain_id, logs) for n in names]
    try:
        separate, sep_params = _layout_of(ros_domain_id, procs, names)
    finally:
        codes = _stop(procs)
        logs.close()
    assert codes == [0] * 5, (codes, (tmp_path / 'separate.log').read_text())
    # composed: one onboard process, the same per-node arguments through --node-args
    domain = pick_free_domain()
    port = free_udp_port()
    log = open(tmp_path / 'onboard.log', 'wb')
    proc = _start([str(venv_bin / 'onboard'),
                   '--node-args', 'image_moments=' + ' '.join(REMAP[1:]),
                   '--node-args', f'mavlink_bridge=-p fcu_url:=udpin:127.0.0.1:{port}'],
                  domain, log)
    try:
        composed, comp_params = _layout_of(domain, [proc], names)
    finally:
        code = _stop([proc])[0]
        log.close()
    text = (tmp_path / 'onboard.log').read_text()
    assert code == 0, text
    # One DDS reader per topic, type and QoS in the composed process (local_delivery's shared
    # readers): the other subscriptions of that topic are on <topic>/_uam_shared, where
    # nobody writes. Named back, every node has the same endpoints as alone; the real topic
    # is subscribed by one node only where the separate layout had one reader per node.
    # contact_wrench and camera_info are polled (uam_common.ros.polled: taken at each node's
    # step, never an executor event), a reader of each node's own in both layouts.
    assert _unshared(composed) == separate
    for topic, alone in (('/cmd/force', 3),):
        assert len(_readers_of(separate, topic)) == alone, separate
        assert len(_readers_of(composed, topic)) == 1, composed
        assert len(_readers_of(composed, topic + SHARED_SUFFIX)) == alone - 1, composed
    for topic, polled in (('/contact_wrench', ['image_moments', 'disturbance_observer',
                                               'hybrid_controller']),
                          ('/camera/camera_info', ['tag_detector', 'image_moments'])):
        assert sorted(_readers_of(separate, topic)) == sorted(polled), separate
        assert sorted(_readers_of(composed, topic)) == sorted(polled), composed
        assert not _readers_of(composed, topic + SHARED_SUFFIX), composed
    # the remap reached image_moments only; the controller still listens to image_moments
    pubs = [t for t, _ in composed['image_moments'][0]]
    assert '/moments_remapped' in pubs and '/image_moments' not in pubs
    assert '/image_moments' in [t for t, _ in _unshared(composed)['hybrid_controller'][1]]
    assert comp_params == sep_params == (True, False, 1.7)
    # the nodes handed their messages over in Python (uam_common.ros.local_delivery), paired
    # by the remapped names: nobody in the process listens to /moments_remapped
    line = next((ln for ln in text.splitlines() if 'local delivery: ' in ln), '')
    assert 'without DDS' in line and '/tag/corners' in line and '/cmd/force' in line, text
    assert '/moments_remapped' not in line, line
    assert 'one DDS reader for' in line and '/cmd/force x3' in line, line
    assert '/contact_wrench' not in line and '/camera/camera_info' not in line, line


def _unshared(layout):
    """Return ``layout`` with each ``<topic>/_uam_shared`` subscription named ``<topic>``."""
    out = {}
    for node, (pubs, subs, srvs, params) in layout.items():
        subs = sorted({(t[:-len(SHARED_SUFFIX)] if t.endswith(SHARED_SUFFIX) else t, k)
                       for t, k in subs})
        out[node] = (pubs, subs, srvs, params)
    return out


def _readers_of(layout, topic):
    """Return the nodes of ``layout`` that subscribe ``topic``."""
    return [node for node, (_, subs, _, _) in layout.items() if topic in [t for t, _ in subs]]


def test_composed_graph_flies_paper_sim_beside_a_busy_loop_on_its_core(tmp_path):
    """The whole paper_sim, vehicle side and a busy loop on CPU 0, the sim on CPU 1.

    The vehicle side runs as docs/onboard.md deploys it: pinned, under SCHED_FIFO 10
    (where the system refuses it, with the normal scheduler; the summary says which).
    """
    from uam_sim.eval.bag_eval import bag_arrays, series_from_arrays
    from uam_sim.eval.eval_cli import BAG_END_TRIM_S
    from uam_sim.eval.metrics import compute_metrics

    scn = load_scenario('paper_sim')
    bag = tmp_path / 'bag'
    sim_cpu = 1 if (os.cpu_count() or 1) > 1 else 0
    graph = GraphProcess(['--scenario', 'paper_sim', '--isolated', '--composed', '--busy', '1',
                          '--rt-priority', '10',
                          '--cpus', 'vehicle=0', '--cpus', 'busy=0', '--cpus', f'sim={sim_cpu}',
                          '--cpus', f'bag={sim_cpu}', '--bag', str(bag),
                          '--log-dir', str(tmp_path / 'logs')])
    try:
        code = graph.wait(scn.duration_s + 90.0)
    finally:
        graph.stop()
    out = '\n'.join(graph.lines)
    logs = ''.join(f'\n== {p.name}\n' + p.read_text(errors='replace')[-1500:]
                   for p in sorted((tmp_path / 'logs').glob('*.log')))
    assert code == 0, out + logs
    assert set(graph.pids()) == {'sim', 'onboard', 'bag'}, out
    assert 'cpus onboard 0' in graph.lines and 'cpus busy 0' in graph.lines, out
    summary = graph.summary()
    assert summary['composed'] and summary['busy'] == 1
    assert [m for _, m in summary['modes']] == ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING',
                                                'RETREAT', 'DONE'], out
    assert not [p for p in graph.all_pids() + [graph.proc.pid] if pid_alive(p)]
    arrays, _ = bag_arrays(str(bag), scn)
    m = compute_metrics(series_from_arrays(arrays, scn), end_trim_s=BAG_END_TRIM_S)
    rmse = {c: m[c]['rmse'] for c in ('fez_n', 'qx_cm', 'qy_cm')}
    assert rmse['fez_n'] <= 0.4 and rmse['qx_cm'] <= 1.2 and rmse['qy_cm'] <= 1.2, (rmse, out)


def test_a_fault_on_a_vehicle_node_hits_the_composed_process(tmp_path):
    """With --composed, stop/kill of any vehicle node signal the one onboard process."""
    from uam_sim.bringup.processes import Supervisor

    sup = Supervisor(dict(os.environ), tmp_path, vehicle=('onboard',),
                     cpus={'vehicle': (0,)})
    sup.aliases = {n: 'onboard' for n in ONBOARD_COMPONENTS}
    child = sup.start('onboard', ['/bin/sleep', '30'])
    try:
        assert sup.process_of('image_moments') == 'onboard'
        assert sup.process_of('sim') == 'sim'
        assert os.sched_getaffinity(child.pid) == {0}
        assert sup.signal('hybrid_controller', signal.SIGKILL) == child.pid
        assert child.proc.wait(5.0) == -signal.SIGKILL
    finally:
        sup.stop()


@pytest.mark.parametrize('items, match', [
    (['vehicle'], 'GROUP=CPUS'), (['nobody=0'], 'GROUP=CPUS'),
    (['sim=x'], 'numbers'), ([f'sim={os.cpu_count()}'], 'CPUs are'),
])
def test_cpu_groups_are_validated(items, match):
    from uam_sim.bringup.processes import parse_cpus

    with pytest.raises(ValueError, match=match):
        parse_cpus(items, ('sim', 'tag_detector'))
    assert parse_cpus(['vehicle=0', 'sim=0-0'], ('sim',)) == {'vehicle': (0,), 'sim': (0,)}


def test_rt_priority_is_parsed_and_a_refusal_explained(monkeypatch):
    from uam_common.errors import NodeConfigError
    from uam_common.ros import node as node_mod

    monkeypatch.setenv(node_mod.RT_PRIORITY_ENV, '')
    assert node_mod.rt_priority_from_env() is None
    monkeypatch.setenv(node_mod.RT_PRIORITY_ENV, '0')
    assert node_mod.rt_priority_from_env() is None
    monkeypatch.setenv(node_mod.RT_PRIORITY_ENV, '20')
    assert node_mod.rt_priority_from_env() == 20
    for bad in ('100', 'high'):
        monkeypatch.setenv(node_mod.RT_PRIORITY_ENV, bad)
        with pytest.raises(NodeConfigError, match=node_mod.RT_PRIORITY_ENV):
            node_mod.rt_priority_from_env()

    def refuse(*_args):
        raise PermissionError(1, 'Operation not permitted')

    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    text = node_mod.apply_rt_priority(10)
    assert text.startswith('SCHED_FIFO priority 10 refused (Operation not permitted)')
    assert 'normal scheduler' in text and 'ulimit -r' in text


def test_an_undeclared_key_in_one_nodes_file_stops_onboard(venv_bin, repo_root, tmp_path,
                                                           ros_domain_id):
    """The params-file check of separate processes holds per node in the container."""
    for name in ('vehicle', 'tag_detector', 'image_moments'):
        text = (repo_root / 'config' / f'{name}.yaml').read_text()
        if name == 'image_moments':
            text += '    not_a_key: 1.0\n'
        (tmp_path / f'{name}.yaml').write_text(text)
    out = subprocess.run([str(venv_bin / 'onboard'), '--components',
                          'tag_detector,image_moments', '--params-dir', str(tmp_path)],
                         capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id)))
    assert out.returncode == 1, out.stderr
    assert 'bad configuration of image_moments' in out.stderr
    assert "'not_a_key'" in out.stderr, out.stderr


def test_composed_refuses_to_pin_one_vehicle_node():
    graph = GraphProcess(['--isolated', '--composed', '--cpus', 'tag_detector=0'])
    assert graph.wait(30.0) == 2, graph.lines
    assert any('share one process' in ln for ln in graph.lines), graph.lines
    assert not graph.pids()
