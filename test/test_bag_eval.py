"""uam-eval --bag: a headless run written into a rosbag2 bag evaluates like the run itself."""

import json

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from uam_perception.conversions import array_to_vector3, sec_to_stamp
from uam_perception.qos import LATCHED as LATCHED_PROFILE, RELIABLE as RELIABLE_PROFILE
from uam_sim.bag.ros_qos import to_bag_qos
from uam_sim.bag.writer import BagWriter
from uam_sim.bag_eval import bag_arrays, series_from_arrays
from uam_sim.eval_cli import BAG_END_TRIM_S, main as eval_main
from uam_sim.metrics import COLUMNS, compute_metrics
from uam_sim.runner import run_closed_loop, RunOptions
from uam_sim.scenario import load_scenario

RELIABLE = [to_bag_qos(RELIABLE_PROFILE)]
LATCHED = [to_bag_qos(LATCHED_PROFILE)]


def _write_bag(path, log, scn, t0_s=1000.0):
    """Write the topics uam-eval reads from a headless RunLog, stamped like the graph."""
    a = log.arrays()
    r_v = scn.R_v

    def header(msg, t):
        msg.header.stamp = sec_to_stamp(t)
        msg.header.frame_id = 'world'
        return msg

    def v3(t, value):
        return header(Vector3Stamped(vector=array_to_vector3(value)), t)

    with BagWriter(path) as w:
        conns = {name: w.add_topic(name, typ, qos) for name, typ, qos in (
            ('/image_moments', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/controller/error', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/disturbance', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/contact_wrench', 'geometry_msgs/msg/WrenchStamped', RELIABLE),
            ('/ground_truth/odom', 'nav_msgs/msg/Odometry', RELIABLE),
            ('/controller/mode', 'std_msgs/msg/String', LATCHED))}
        prev_mode = None
        for i, t_rel in enumerate(a['t_s']):
            t = t0_s + float(t_rel)
            t_ns = int(round(t * 1e9))
            if a['mode'][i] != prev_mode:
                prev_mode = a['mode'][i]
                w.write(conns['/controller/mode'], t_ns,
                        serialize_message(String(data=f'{prev_mode}: test')))
            q = a['q_meas'][i]
            if not np.all(np.isfinite(q)):
                continue
            for name, value in (('/image_moments', q), ('/controller/error', q - a['q_star'][i]),
                                ('/disturbance', a['d_hat_w'][i])):
                w.write(conns[name], t_ns, serialize_message(v3(t, value)))
            # the force on the UAM in base_link; the body is logged level (paper_sim: the
            # camera sits at the body origin, so the odometry is the camera position)
            wrench = header(WrenchStamped(), t)
            wrench.wrench.force = array_to_vector3(-r_v @ a['h_true'][i])
            w.write(conns['/contact_wrench'], t_ns, serialize_message(wrench))
            odom = header(Odometry(), t)
            p = a['p_cam_w'][i]
            odom.pose.pose.position.x, odom.pose.pose.position.y = float(p[0]), float(p[1])
            odom.pose.pose.position.z = float(p[2])
            odom.pose.pose.orientation.w = 1.0
            w.write(conns['/ground_truth/odom'], t_ns, serialize_message(odom))


@pytest.fixture(scope='module')
def run_and_bag(tmp_path_factory):
    scn = load_scenario('paper_sim')
    log = run_closed_loop(scn, RunOptions(ideal_features=True, seed=4))
    path = tmp_path_factory.mktemp('bags') / 'run'
    _write_bag(path, log, scn)
    return scn, log, path


def test_bag_metrics_equal_the_headless_ones(run_and_bag):
    scn, log, path = run_and_bag
    a = log.arrays()
    # the headless truth, with the same end trim the bag evaluation applies
    direct = compute_metrics(series_from_arrays(a, scn), end_trim_s=BAG_END_TRIM_S)
    arrays, transitions = bag_arrays(str(path), scn)
    from_bag = compute_metrics(series_from_arrays(arrays, scn), end_trim_s=BAG_END_TRIM_S)
    # the bag drops the frames before the first detection; windows agree to one period
    assert from_bag['window_s'][0] == pytest.approx(direct['window_s'][0] - a['t_s'][
        np.flatnonzero(np.isfinite(a['q_meas'][:, 0]))[0]], abs=0.03)
    for c in COLUMNS:
        assert from_bag[c]['rmse'] == pytest.approx(direct[c]['rmse'], rel=0.05, abs=1e-3), c
    assert [m for _, m, _ in transitions][:3] == ['POSITIONING', 'CONTACT', 'SLIDING']


def test_uam_eval_bag_cli_writes_table_json_and_plots(run_and_bag, tmp_path, capsys):
    scn, log, path = run_and_bag
    out = tmp_path / 'm.json'
    plots = tmp_path / 'plots'
    assert eval_main(['--bag', str(path), '--json', str(out), '--plots', str(plots),
                      '--vs', str(path)]) == 0
    doc = json.loads(out.read_text())
    assert set(COLUMNS) <= set(doc) and doc['seeds'] == 1
    assert sorted(p.name for p in plots.glob('*.png')) == sorted(
        ['contact_force.png', 'moments.png', 'observer.png', 'path_3d.png',
         'positions.png'])
    text = capsys.readouterr().out
    assert '| bag' in text and '| vs' in text


def test_uam_eval_bag_errors_are_one_line(tmp_path, capsys):
    assert eval_main(['--bag', str(tmp_path / 'nope')]) == 2
    err = capsys.readouterr().err
    assert 'nope' in err and 'Traceback' not in err
    empty = tmp_path / 'empty'
    with BagWriter(empty) as w:
        w.add_topic('/imu', 'sensor_msgs/msg/Imu', RELIABLE)
    assert eval_main(['--bag', str(empty)]) == 2
    assert 'image_moments' in capsys.readouterr().err
