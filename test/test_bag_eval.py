"""uam-eval --bag: a headless run written into a rosbag2 bag evaluates like the run itself."""

import json

from geometry_msgs.msg import Point32, PolygonStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import String
from uam_bag.ros_qos import to_bag_qos
from uam_bag.writer import BagWriter
from uam_common.ros.conversions import array_to_vector3, sec_to_stamp
from uam_common.ros.qos import (LATCHED as LATCHED_PROFILE, RELIABLE as RELIABLE_PROFILE,
                                SENSOR as SENSOR_PROFILE)
from uam_sim.eval.bag_eval import bag_arrays, series_from_arrays, stage_latencies
from uam_sim.eval.eval_cli import BAG_END_TRIM_S, main as eval_main
from uam_sim.eval.metrics import COLUMNS, compute_metrics
from uam_sim.eval.runner import run_closed_loop, RunOptions
from uam_sim.world.scenario import load_scenario

RELIABLE = [to_bag_qos(RELIABLE_PROFILE)]
LATCHED = [to_bag_qos(LATCHED_PROFILE)]
SENSOR = [to_bag_qos(SENSOR_PROFILE)]
# Receive delays after the image stamp, s, like the graph's stages: every tenth frame the
# detector is late by LATE_S.
DELAY_S = {'/camera/image_raw': 0.002, '/tag/corners': 0.010, '/image_moments': 0.015,
           '/disturbance': 0.018, '/cmd/force': 0.020}
LATE_S = 0.050


def _write_bag(path, log, scn, t0_s=1000.0):
    """Write the topics uam-eval reads from a headless RunLog, stamped like the graph.

    Every period is an image (with corners when the tag was seen); the stages downstream
    arrive ``DELAY_S`` (+ ``LATE_S`` every tenth frame) after the image stamp, and a blind
    command repeats the stamp of each hundredth frame 0.3 s later.
    """
    a = log.arrays()
    r_v = scn.R_v
    records = []

    def header(msg, t):
        msg.header.stamp = sec_to_stamp(t)
        msg.header.frame_id = 'world'
        return msg

    def v3(t, value):
        return header(Vector3Stamped(vector=array_to_vector3(value)), t)

    with BagWriter(path) as w:
        conns = {name: w.add_topic(name, typ, qos) for name, typ, qos in (
            ('/camera/image_raw', 'sensor_msgs/msg/Image', SENSOR),
            ('/tag/corners', 'geometry_msgs/msg/PolygonStamped', RELIABLE),
            ('/image_moments', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/controller/error', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/disturbance', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/cmd/force', 'geometry_msgs/msg/Vector3Stamped', RELIABLE),
            ('/contact_wrench', 'geometry_msgs/msg/WrenchStamped', RELIABLE),
            ('/ground_truth/odom', 'nav_msgs/msg/Odometry', RELIABLE),
            ('/controller/mode', 'std_msgs/msg/String', LATCHED))}

        def put(name, t, msg, delay_s=0.0):
            records.append((int(round((t + delay_s) * 1e9)), name, serialize_message(msg)))

        prev_mode = None
        for i, t_rel in enumerate(a['t_s']):
            t = t0_s + float(t_rel)
            late = LATE_S if i % 10 == 0 else 0.0
            if a['mode'][i] != prev_mode:
                prev_mode = a['mode'][i]
                put('/controller/mode', t, String(data=f'{prev_mode}: test'))
            put('/camera/image_raw', t, header(Image(encoding='mono8'), t),
                DELAY_S['/camera/image_raw'])
            corners = a['corners_px'][i]
            if np.all(np.isfinite(corners)):
                poly = header(PolygonStamped(), t)
                poly.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in corners]
                put('/tag/corners', t, poly, DELAY_S['/tag/corners'] + late)
            q = a['q_meas'][i]
            if not np.all(np.isfinite(q)):
                continue
            for name, value in (('/image_moments', q), ('/controller/error', q - a['q_star'][i]),
                                ('/disturbance', a['d_hat_w'][i]),
                                ('/cmd/force', a['f_cmd_w'][i])):
                put(name, t, v3(t, value), DELAY_S.get(name, DELAY_S['/image_moments']) + late)
            if i % 100 == 0:
                put('/cmd/force', t, v3(t, a['f_cmd_w'][i]), 0.3)     # a blind command
            # the force on the UAM in base_link; the body is logged level (paper_sim: the
            # camera sits at the body origin, so the odometry is the camera position)
            wrench = header(WrenchStamped(), t)
            wrench.wrench.force = array_to_vector3(-r_v @ a['h_true'][i])
            put('/contact_wrench', t, wrench)
            odom = header(Odometry(), t)
            p = a['p_cam_w'][i]
            odom.pose.pose.position.x, odom.pose.pose.position.y = float(p[0]), float(p[1])
            odom.pose.pose.position.z = float(p[2])
            odom.pose.pose.orientation.w = 1.0
            put('/ground_truth/odom', t, odom)
        for t_ns, name, data in sorted(records, key=lambda r: r[0]):    # in receive order
            w.write(conns[name], t_ns, data)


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
        ['contact_force.png', 'corners_px.png', 'moments.png', 'observer.png', 'path_3d.png',
         'positions.png', 'scene_3d.png'])             # corners_px: the bag has tag/corners
    text = capsys.readouterr().out
    assert '| bag' in text and '| vs' in text
    assert 'latency from the image stamp' in text and 'images without corners: ' in text
    row = [line for line in text.splitlines() if line.startswith('| tag/corners ')][0]
    assert row.split('|')[3].strip() == '10.0'        # p50 ms


def test_stage_latencies_from_the_image_stamp_to_the_bag(run_and_bag):
    scn, log, path = run_and_bag
    a = log.arrays()
    report = stage_latencies(str(path))
    seen = np.all(np.isfinite(a['corners_px'].reshape(len(a['t_s']), -1)), axis=1)
    assert report.images == len(a['t_s']) and 0 < report.images_without_corners
    assert report.images_without_corners == int(np.count_nonzero(~seen))
    stages = {st.topic: st for st in report.stages}
    assert stages['/camera/image_raw'].max_ms == pytest.approx(2.0, abs=1e-3)
    assert stages['/tag/corners'].count == int(np.count_nonzero(seen))
    for topic in ('/tag/corners', '/image_moments', '/disturbance', '/cmd/force'):
        st = stages[topic]
        assert st.p50_ms == pytest.approx(1e3 * DELAY_S[topic], abs=1e-3), topic
        assert st.p99_ms == pytest.approx(1e3 * (DELAY_S[topic] + LATE_S), abs=1e-3), topic
        assert st.max_ms == pytest.approx(1e3 * (DELAY_S[topic] + LATE_S), abs=1e-3), topic
    # the blind commands repeat a stamp 0.3 s later: only the first arrival counts
    assert stages['/cmd/force'].count == stages['/image_moments'].count


def test_uam_eval_bag_errors_are_one_line(tmp_path, capsys):
    assert eval_main(['--bag', str(tmp_path / 'nope')]) == 2
    err = capsys.readouterr().err
    assert 'nope' in err and 'Traceback' not in err
    empty = tmp_path / 'empty'
    with BagWriter(empty) as w:
        w.add_topic('/imu', 'sensor_msgs/msg/Imu', RELIABLE)
    assert eval_main(['--bag', str(empty)]) == 2
    assert 'image_moments' in capsys.readouterr().err
