"""``uam-graph --cpu-quota F``: the vehicle side in a cgroup CPU quota (issue 20)."""

import os

import pytest
from uam_bag.reader import bag_info
from uam_common.ros.callback_cpu import read_snapshots
from uam_sim.bringup.client import GraphProcess
from uam_sim.bringup.cpu_quota import CpuQuota, CpuQuotaError
from uam_sim.bringup.graph import bag_topics
from uam_sim.eval.bag_eval import TOPICS


def test_a_quota_the_machine_cannot_give_is_refused_before_starting_anything():
    graph = GraphProcess(['--isolated', '--composed', '--cpu-quota', '99'])
    assert graph.wait(30.0) == 1, graph.lines
    assert any('--cpu-quota 99' in ln and 'fraction of one core' in ln
               for ln in graph.lines), graph.lines
    assert not graph.pids()


def test_the_composed_vehicle_runs_in_the_quota_and_the_summary_says_what_it_used(tmp_path):
    """Also: the onboard process writes its per-callback CPU; a bag of the eval topics only.

    With UAM_CALLBACK_CPU_DIR the process writes its callbacks' CPU; ``--bag-topics eval``
    records what uam-eval reads and nothing else of the vehicle's.
    """
    try:
        CpuQuota(0.5, name=f'uam_probe_{os.getpid()}').close()
    except CpuQuotaError as err:
        pytest.skip(f'no writable cgroup here: {err}')
    bag = tmp_path / 'bag'
    graph = GraphProcess(['--isolated', '--composed', '--cpu-quota', '0.5', '--no-start',
                          '--duration', '4', '--bag', str(bag), '--bag-topics', 'eval'],
                         env=dict(os.environ, UAM_CALLBACK_CPU_DIR=str(tmp_path)))
    assert graph.wait_line('cpu-quota onboard 0.50 of one core', 60.0) is not None, \
        graph.lines
    assert graph.wait(90.0) == 0, graph.lines[-5:]
    quota = graph.summary()['cpu_quota']
    assert quota['fraction'] == 0.5 and quota['quota_us'] == 50000
    assert quota['cpu_s'] > 0.0                # the onboard process ran inside it
    group = quota['cgroup'].split(' ', 1)[1]
    assert not os.path.exists(group)           # removed once its processes ended
    snaps = {s['process']: s for s in read_snapshots(str(tmp_path))}
    assert set(snaps) == {'onboard', 'sim'}, snaps.keys()
    keys = snaps['onboard']['callbacks']
    assert 'tag_detector sub /camera/image_raw' in keys, keys
    assert keys['tag_detector sub /camera/image_raw'][1] > 0     # frames came in
    recorded = {t.name for t in bag_info(str(bag)).topics}
    assert {'/ground_truth/odom', '/image_moments', '/contact_wrench'} <= recorded, recorded
    assert recorded <= set(TOPICS), recorded    # no imu, diagnostics, markers ...


def test_bag_topics_are_read_relative_to_the_vehicle():
    assert bag_topics(None) is None
    assert bag_topics('eval') == [t.lstrip('/') for t in TOPICS]
    assert bag_topics(' imu, /cmd/force ,') == ['imu', 'cmd/force']
    with pytest.raises(ValueError, match='no topic named'):
        bag_topics(' , ')
