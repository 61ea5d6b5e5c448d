"""The vehicle and the ground station on two hosts joined by a radio link (issue 16, item 4).

Two Linux network namespaces joined by a veth pair (``uam_sim.bringup.netns.GroundLink``):
the vehicle host runs ``uam-graph --no-start`` (the five vehicle nodes, the sim standing in
for the camera and the autopilot, and the vehicle's own bag), the ground host ``uam-bag
record --all``, the operator's ``MissionClient`` and a listener of controller/mode and
fcu/state (``uam_sim.bringup.ground_trial``). Discovery the Jazzy way:
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``ROS_STATIC_PEERS=<the other host>``.

First the namespaces themselves (ping across, tbf on both ends, cut, restore, teardown
even when the body raises) and the discovery settings (the PyPI wheels' rmw_fastrtps
honours them: with the peer a listener across the link hears the talker, without it it
hears nothing while a listener on the talker's own host does). Then the whole ``paper_sim``
three times (about 50 s each): the link unlimited (the reference), rate-limited to 2 Mbit/s
with the ground recording every topic but camera/image_raw (``-x '^/camera/image_raw$'``:
over the radio the raw images would fill the link and starve the operator's own services,
docs/deploy.md; they are in the vehicle's bag), and cut for 5 s from 2 s into SLIDING
(both ends down and up again while the vehicle slides). The 2 Mbit/s limit is on from
before the bring-up (the ground finds the vehicle's services across it) and, from
controller/start on, lifted and put back every 2 s.
Acceptance: DONE, fez <= 0.4 N in the vehicle's bag, no run of more than 5 camera frames
without cmd/force or image_moments in the vehicle's bag, after the cut the ground has
fcu/state and the vehicle's current controller/mode within 3 s, and the link does not slow
the vehicle's loop. That is judged inside each flight, not against the reference flight:
on this 2-core machine shared with other jobs the load moves from one minute to the next,
and every latency with it (two fresh-clone runs failed a p99 <= 1.5 x reference bound with
references of 18.5 / 21.6 ms; nine flights back to back at load 7-13 gave reference p99s
of 78.5-107.7 ms). The flight is cut into 2 s blocks at the edges of the link's windows
(limited, or cut and the 3 s after), and per block the p95 of image -> cmd/force is taken;
the median over the blocks in the windows must be <= 1.5 x the median over the blocks
around them (``link_eval.block_quantiles``; the cut's within 6 s). A link that slows the
loop slows every block it touches; a 1 s burst of another job lifts one block, which
moved a pooled p99 of the same split by 3.5 x in one flight and this median by 1.14 x.
Null, on flights with no link effect (nine of main and two reference flights): alternate
2 s windows 0.78-1.28 (44 splits), an 8 s window against the blocks around it 0.71-1.26
(88); with 4 s windows a burst of 4 s could fill two of them (0.67-1.50, and one limited
flight at 1.51), hence 2 s. A vehicle loop that the link slows fails it (docs/deploy.md:
the controller stalled 100 ms every 10th image while the link was limited or cut).
Figures are printed (``pytest -s``) and in docs/deploy.md.

Needs root and iproute2; otherwise skipped with the reason (``netns.unavailable_reason``).
"""

import subprocess
import sys
import threading
import time
from typing import Tuple

import pytest

from uam_sim.bringup.ground_trial import fly_over_link, SIM_ONLY_TOPICS, TrialResult, VIEW_TOPICS
from uam_sim.bringup.netns import GROUND, GroundLink, unavailable_reason, VEHICLE
from uam_sim.eval.link_eval import link_figures, LinkFigures, WINDOW_AFTER_S
from uam_sim.world.scenario import load_scenario

REASON = unavailable_reason()
if REASON is not None:
    pytest.skip(f'ground link test needs network namespaces: {REASON}',
                allow_module_level=True)

MODES = ['IDLE', 'POSITIONING', 'CONTACT', 'SLIDING', 'RETREAT', 'DONE']
FEZ_MAX_N = 0.4
SLOWER_FACTOR = 1.5
MAX_RUN_FRAMES = 5            # "a few frame periods" without a command in the vehicle's bag
RECOVER_S = 3.0
CUT_AT_S, CUT_FOR_S = 2.0, 5.0     # inside the 10.5 s of SLIDING
LIMIT_BLOCK_S = 2.0           # the 2 Mbit/s limit lifted and put back this often
MIN_BLOCKS = 3                # 2 s blocks in the link's windows and around them, at least

TALKER = """
import sys
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('link_talker')
pub = node.create_publisher(String, sys.argv[1], 10)
node.create_timer(0.05, lambda: pub.publish(String(data='x')))
rclpy.spin(node)
"""
LISTENER = """
import sys
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('link_listener')
node.create_subscription(String, sys.argv[1], lambda m: print('got', flush=True), 10)
rclpy.spin(node)
"""


RECEIVER = """
import socket, sys
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind((sys.argv[1], 47999))
print('ready', flush=True)
sys.stdin.readline()                 # the sender is sending now
sock.settimeout(1.5)
try:
    sock.recvfrom(64)
    print('got', flush=True)
except socket.timeout:
    print('nothing', flush=True)
"""
SENDER = """
import socket, sys, time
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for i in range(400):
    try:
        sock.sendto(b'x', (sys.argv[1], 47999))
    except OSError:
        pass
    if i == 0:
        print('sending', flush=True)
    time.sleep(0.025)
"""


def _crosses(link: GroundLink, host: str) -> bool:
    """Return True when UDP datagrams sent on ``host`` reach the other host (in 1.5 s)."""
    peer = GROUND if host == VEHICLE else VEHICLE
    rx = subprocess.Popen(link.argv(peer, [sys.executable, '-c', RECEIVER, link.ip[peer]]),
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    tx = subprocess.Popen(link.argv(host, [sys.executable, '-c', SENDER, link.ip[peer]]),
                          stdout=subprocess.PIPE, text=True)
    try:
        assert rx.stdout.readline().strip() == 'ready'
        assert tx.stdout.readline().strip() == 'sending'
        rx.stdin.write('go\n')
        rx.stdin.flush()
        return rx.stdout.readline().strip() == 'got'
    finally:
        for proc in (tx, rx):
            proc.kill()
            proc.wait(10.0)


def _namespaces() -> str:
    return subprocess.run(['ip', 'netns', 'list'], stdout=subprocess.PIPE, check=True,
                          text=True).stdout


def test_link_limits_cuts_restores_and_always_cleans_up():
    """UDP across, tbf on both ends, down/up; teardown kills and deletes, even on error."""
    with GroundLink() as link:
        names = dict(link.ns)
        assert _crosses(link, VEHICLE) and _crosses(link, GROUND)
        link.limit('2mbit')
        for host in (VEHICLE, GROUND):
            qdisc = subprocess.run(link.argv(host, ['tc', 'qdisc', 'show', 'dev',
                                                    link.dev[host]]),
                                   stdout=subprocess.PIPE, text=True, check=True).stdout
            assert 'tbf' in qdisc and 'rate 2Mbit' in qdisc, qdisc
        link.unlimit()
        link.cut()
        assert not _crosses(link, VEHICLE)
        link.restore()
        assert _crosses(link, VEHICLE)
    listed = _namespaces()
    assert names[VEHICLE] not in listed and names[GROUND] not in listed
    sleeper = None
    with pytest.raises(RuntimeError, match='body failed'):
        with GroundLink() as link:
            names = dict(link.ns)
            sleeper = subprocess.Popen(link.argv(VEHICLE, ['sleep', '600']))
            deadline = time.monotonic() + 10.0     # until ip netns exec has joined it
            while sleeper.pid not in link.pids(link.ns[VEHICLE]) and \
                    time.monotonic() < deadline:
                time.sleep(0.02)
            raise RuntimeError('body failed')
    try:
        assert sleeper.wait(10.0) == -9      # killed by the teardown, by its pid
    finally:
        sleeper.kill()
    listed = _namespaces()
    assert names[VEHICLE] not in listed and names[GROUND] not in listed


class _Counter:
    """A listener process whose 'got' lines are counted."""

    def __init__(self, link: GroundLink, host: str, env, topic: str) -> None:
        self.proc = subprocess.Popen(link.argv(host, [sys.executable, '-c', LISTENER, topic]),
                                     env=env, stdout=subprocess.PIPE, text=True,
                                     start_new_session=True)
        self.count = 0
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for _ in self.proc.stdout:
            self.count += 1

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(10.0)


def _no_peer(env):
    env = dict(env)
    del env['ROS_STATIC_PEERS']
    return env


def test_discovery_crosses_the_link_when_one_side_names_the_other(ros_domain_id):
    """LOCALHOST + ROS_STATIC_PEERS on either side: heard across; on neither: not.

    Talker ``a`` names the ground as its static peer, talker ``b`` names nobody; a
    listener on the vehicle (its own host) hears ``b``, the control.
    """
    with GroundLink() as link:
        v_env, g_env = link.env(VEHICLE), link.env(GROUND)
        talkers = [subprocess.Popen(link.argv(VEHICLE, [sys.executable, '-c', TALKER, topic]),
                                    env=env, start_new_session=True)
                   for topic, env in (('link_a', v_env), ('link_b', _no_peer(v_env)))]
        listeners = {
            'ground peer, talker none': _Counter(link, GROUND, g_env, 'link_b'),
            'ground none, talker peer': _Counter(link, GROUND, _no_peer(g_env), 'link_a'),
            'ground none, talker none': _Counter(link, GROUND, _no_peer(g_env), 'link_b'),
            'own host, none': _Counter(link, VEHICLE, _no_peer(v_env), 'link_b')}
        heard = [k for k in listeners if k != 'ground none, talker none']
        try:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline and not all(
                    listeners[k].count >= 40 for k in heard):
                time.sleep(0.1)
            counts = {k: c.count for k, c in listeners.items()}
        finally:
            for proc in [c.proc for c in listeners.values()] + talkers:
                proc.kill()
                proc.wait(10.0)
    assert all(counts[k] >= 40 for k in heard), counts
    assert counts['ground none, talker none'] == 0, counts


# ------------------------------------------------------------------ the flights
SCENARIO = 'paper_sim'


def _fly(case: str, out_dir) -> Tuple[TrialResult, LinkFigures]:
    with GroundLink() as link:
        res = fly_over_link(link, case, SCENARIO, out_dir, cut_at_s=CUT_AT_S,
                            cut_for_s=CUT_FOR_S, limit_block_s=LIMIT_BLOCK_S)
    print(res.figures())
    assert res.modes == MODES and res.final_mode == 'DONE', (res.figures(), res.notes,
                                                             res.mode_lines)
    fig = link_figures(res.vehicle_bag, res.ground_bag, load_scenario(SCENARIO),
                       res.link_windows, WINDOW_AFTER_S if case == 'cut' else 0.0)
    print(f'{case:<9} {fig.line()}')
    return res, fig


def _check_not_slowed(fig: LinkFigures) -> None:
    """Assert the link's blocks' median p95 <= 1.5 x that of the blocks around them."""
    assert fig.window_blocks >= MIN_BLOCKS and fig.rest_blocks >= MIN_BLOCKS, (fig.line(),
                                                                               fig.notes)
    assert fig.window_block_ms <= SLOWER_FACTOR * fig.rest_block_ms, fig.line()


def _check_vehicle(res: TrialResult, fig: LinkFigures, out_dir) -> None:
    where = f'{res.figures()} {fig.line()} (logs in {out_dir})'
    assert res.vehicle_exit == 0 and res.ground_exit == 0 and res.ground_done, where
    assert fig.fez_rmse_n <= FEZ_MAX_N, where
    for topic, gap in fig.gaps.items():
        assert gap['frames'] > 0 and gap['run'] <= MAX_RUN_FRAMES, (topic, where)


@pytest.fixture(scope='module')
def reference(tmp_path_factory) -> Tuple[TrialResult, LinkFigures]:
    """Fly with the link unlimited (every case is judged against its latency)."""
    out = tmp_path_factory.mktemp('ground_link_reference')
    res, fig = _fly('reference', out)
    _check_vehicle(res, fig, out)
    return res, fig


def test_reference_flight_over_an_unlimited_link(reference):
    """The vehicle flies to DONE with the ground driving it from the other host."""
    _, fig = reference
    assert fig.cmd_count > 100 and fig.cmd_p99_ms > 0
    assert fig.ground_counts.get('/controller/mode', 0) >= len(MODES)


def test_a_2mbit_link_with_the_ground_recording(tmp_path):
    """Rate-limit both ways to 2 Mbit/s, the ground recording (all but images): no effect.

    The limit on from before the bring-up, from the start on lifted and put back every 2 s.
    """
    res, fig = _fly('limited', tmp_path)
    _check_vehicle(res, fig, tmp_path)
    assert len(res.link_windows) >= 3, res.link_windows   # limited, lifted, limited, ...
    _check_not_slowed(fig)
    # the ground subscribed every topic the vehicle has but the raw images, the simulator's
    # own ground truth and markers and the 3D view's streams (docs/deploy.md), and heard
    # the state it needs
    missing = set(fig.vehicle_counts) - set(fig.ground_counts)
    left_out = set(SIM_ONLY_TOPICS + VIEW_TOPICS) & set(fig.vehicle_counts)
    assert missing == {'/camera/image_raw'} | left_out, (missing, fig.line())
    for topic in ('/controller/mode', '/fcu/state', '/cmd/force'):
        assert fig.ground_counts[topic] > 0, (topic, fig.line())


def test_the_link_cut_for_5_s_while_sliding(tmp_path):
    """Both ends down 5 s from SLIDING + 2 s: the vehicle flies on, the ground catches up."""
    res, fig = _fly('cut', tmp_path)
    _check_vehicle(res, fig, tmp_path)
    _check_not_slowed(fig)
    assert res.cut_mode == 'SLIDING', res.figures()
    assert res.fcu_after_s is not None and res.fcu_after_s <= RECOVER_S, res.figures()
    assert res.mode_after_s is not None and res.mode_after_s <= RECOVER_S, res.figures()
