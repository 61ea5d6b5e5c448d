"""See the flight: tf2 frames, markers, the Foxglove layout and the inspection report.

Pure parts first (the frame geometry, the markers, the report's stretches, the tf2_msgs
fixture against ROS Jazzy's definition and a TFMessage over DDS between two processes), then
one short graph flight recorded into a bag (``uam-graph --bag``, the short ``paper_sim`` of
test_graph.py): its tf tree is connected, ``world -> base_link`` is ``ground_truth/odom``, the
vehicle's frames put the tag where it is, the markers carry the documented namespaces, the
Foxglove layout names only topics the graph published, and ``uam-eval --bag --plots
--report`` renders it.
"""

import json
import math
import os
import pathlib
import re
import subprocess
import sys
import textwrap
import time

from geometry_msgs.msg import TransformStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message
from rosbags.typesys import get_typestore, Stores
from tf2_msgs.msg import TFMessage
from uam_bag.reader import bag_info, read_bag
from uam_common.geometry import quat_to_rot, rot_zyx
from uam_common.ros.qos import TF
from uam_common.ros.viz import tf_message
from uam_common.scene import (FORCE_ARROW_M_PER_N, mounting_transforms, SIM_NAMESPACES,
                              tag_seen_transform, Transform, transform, vehicle_markers,
                              VEHICLE_NAMESPACES, virtual_camera_transform)
from uam_sim.bringup.client import GraphProcess
from uam_sim.bringup.short_scenario import write_short_paper_sim
from uam_sim.eval.eval_cli import main as eval_main
from uam_sim.eval.report import ABOVE, LOST, stretches
from uam_sim.world.scenario import load_scenario
from uam_sim.world.scene import PathRecorder, reference_path_w, world_markers, world_transforms

LAYOUT = pathlib.Path(__file__).resolve().parents[1] / 'config/foxglove/uam_inspection.json'


def _rot_angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))


def _random_rotation(rng) -> np.ndarray:
    return rot_zyx(*rng.uniform(-math.pi, math.pi, 3))


# --------------------------------------------------------------------------- pure
def test_the_vehicle_frames_compose_to_r_v_and_the_tag():
    """The chain world -> base_link -> camera -> virtual_camera is R_v; tag_seen is the tag."""
    rng = np.random.default_rng(0)
    r_v = rot_zyx(-math.pi / 2, 0.0, math.pi)
    for _ in range(20):
        R, r_c, r_bs = (_random_rotation(rng) for _ in range(3))
        p = rng.uniform(-1, 1, 3)
        cam_b, tool_b = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
        cam, tool, sensor = mounting_transforms(r_c, cam_b, r_bs, tool_b)
        assert (cam.child, tool.child, sensor.child) == ('camera_optical', 'tool_tip',
                                                         'force_sensor')
        w_b = transform('world', 'base_link', p, R).matrix()
        r_vc = r_v.T @ R @ r_c                          # DESIGN (5)
        w_v = w_b @ cam.matrix() @ virtual_camera_transform(r_vc).matrix()
        np.testing.assert_allclose(w_v[:3, :3], r_v, atol=1e-9)
        np.testing.assert_allclose(w_v[:3, 3], p + R @ cam_b, atol=1e-12)
        p_tag = rng.uniform(-1, 1, 3)
        q = r_v.T @ (p_tag - w_v[:3, 3])               # q: the tag centroid in V
        np.testing.assert_allclose((w_v @ tag_seen_transform(q).matrix())[:3, 3], p_tag,
                                   atol=1e-9)
        np.testing.assert_allclose((w_b @ tool.matrix())[:3, 3], p + R @ tool_b, atol=1e-12)
        np.testing.assert_allclose((w_b @ sensor.matrix())[:3, :3], R @ r_bs, atol=1e-9)


def test_vehicle_markers_scale_the_force_arrow_in_newtons():
    specs = vehicle_markers([0.0, 3.0, 4.0], 'SLIDING')
    assert tuple(s.ns for s in specs) == VEHICLE_NAMESPACES
    arrow = specs[1]
    assert arrow.frame == 'force_sensor' and not arrow.delete
    np.testing.assert_allclose(np.linalg.norm(arrow.points[1]), 5.0 * FORCE_ARROW_M_PER_N)
    assert specs[2].text == 'SLIDING'
    for bad in (None, [0.0, 0.0, 0.01], [math.nan, 0.0, 1.0]):
        assert vehicle_markers(bad, 'IDLE')[1].delete


def test_world_scene_of_paper_sim():
    scn = load_scenario('paper_sim')
    s = scn.plant.surface
    surface, tag = world_transforms(s.point_w, s.normal_w, scn.tag_center_w, scn.tag_R_w)
    np.testing.assert_allclose(surface.matrix()[:3, 2], s.normal_w, atol=1e-12)
    np.testing.assert_allclose(tag.translation, scn.tag_center_w)
    ref = reference_path_w(scn.mission.trajectory, scn.tag_center_w, scn.R_v, s.point_w,
                           s.normal_w)
    # On the plane, and under the camera's reference p* = p_tag - R_v q*.
    np.testing.assert_allclose((ref - np.asarray(s.point_w)) @ np.asarray(s.normal_w), 0.0,
                               atol=1e-12)
    q0 = np.asarray(scn.mission.trajectory.sample(0.0)[0])
    p0 = scn.p_star_w(q0)
    np.testing.assert_allclose(ref[0], p0 - (p0 - s.point_w) @ s.normal_w * np.asarray(
        s.normal_w), atol=1e-12)
    path = PathRecorder(period_s=0.1)
    added = [path.add(t, (t, 0.0, 0.0), 5.0) for t in np.arange(0.0, 1.0, 0.02)]
    assert sum(added) == 10
    specs = world_markers(scn.camera.tag_size_m, path, 5.0, ref)
    assert tuple(m.ns for m in specs) == SIM_NAMESPACES
    assert len(specs[2].colors) == len(specs[2].points) == 10


def test_report_stretches_while_sliding():
    t = np.arange(0.0, 10.0, 0.1)
    mode = np.array(['CONTACT'] * 20 + ['SLIDING'] * 70 + ['RETREAT'] * 10)
    h = np.full(t.shape, 5.0)
    h[:20] = 9.0                      # CONTACT is not judged
    h[40:45] = 6.5                    # above the band
    h[60:62] = 0.2                    # lost
    h[95:] = 0.0                      # RETREAT is not judged
    found = stretches(t, mode, h, 5.0, 1.0)
    assert [(s.kind, s.i0, s.i1) for s in found] == [(ABOVE, 40, 44), (LOST, 60, 61)]
    assert found[0].extreme_n == 6.5 and found[1].extreme_n == 0.2
    np.testing.assert_allclose(found[0].duration_s, 0.4)


def test_tf2_msgs_is_ros_jazzys_tfmessage():
    """The fixture (or a ROS install's own) is Jazzy's type: same fields, CDR and hash."""
    assert TFMessage.get_fields_and_field_types() == {
        'transforms': 'sequence<geometry_msgs/TransformStamped>'}
    store = get_typestore(Stores.ROS2_JAZZY)
    tr = Transform('world', 'base_link', (1.0, 2.0, 3.0), (0.5, 0.5, 0.5, 0.5))
    msg = tf_message([tr, tr], rclpy.time.Time(seconds=7, nanoseconds=5).to_msg())
    back = store.deserialize_cdr(bytes(serialize_message(msg)), 'tf2_msgs/msg/TFMessage')
    assert len(back.transforms) == 2
    t0 = back.transforms[0]
    assert (t0.header.frame_id, t0.child_frame_id, t0.header.stamp.sec) == (
        'world', 'base_link', 7)
    assert (t0.transform.translation.z, t0.transform.rotation.w) == (3.0, 0.5)
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    found = [pathlib.Path(p) / 'share/tf2_msgs/msg/TFMessage.json'
             for p in prefixes + [sys.prefix]]
    found = [f for f in found if f.is_file()]
    assert found, 'no share/tf2_msgs/msg/TFMessage.json in the prefixes'
    desc = json.loads(found[0].read_text())
    assert desc['type_hashes'][0]['hash_string'] == store.hash_rihs01('tf2_msgs/msg/TFMessage')


PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
    from uam_common.ros.qos import TF
    rclpy.init(domain_id=int(sys.argv[1]))
    node = rclpy.create_node('tf_publisher')
    pub = node.create_publisher(TFMessage, '/tf', TF)
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = 'world', 'base_link'
    t.transform.translation.x, t.transform.rotation.w = 1.25, 1.0
    end = time.monotonic() + 60.0
    while time.monotonic() < end:
        pub.publish(TFMessage(transforms=[t]))
        rclpy.spin_once(node, timeout_sec=0.05)
""")


def test_a_tfmessage_crosses_dds_from_another_process(rclpy_context, ros_domain_id):
    got = []
    node = rclpy.create_node('tf_listener', context=rclpy_context)
    node.create_subscription(TFMessage, '/tf', got.append, TF)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(ros_domain_id)])
    try:
        end = time.monotonic() + 60.0
        while not got and time.monotonic() < end and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
    finally:
        proc.kill()
        proc.wait(10)
        executor.shutdown()
        node.destroy_node()
    assert got, 'no TFMessage arrived from the other process'
    t = got[0].transforms[0]
    assert isinstance(t, TransformStamped)
    assert (t.child_frame_id, t.transform.translation.x) == ('base_link', 1.25)


def test_the_foxglove_layout_is_valid_json_with_every_panel_placed():
    doc = json.loads(LAYOUT.read_text())
    placed = set(re.findall(r'"([A-Za-z0-9]+![a-z_0-9]+)"', json.dumps(doc['layout'])))
    assert placed == set(doc['configById'])
    kinds = {k.split('!')[0] for k in placed}
    assert {'3D', 'Image', 'Plot', 'StateTransitions'} <= kinds


def layout_topics() -> set:
    """Return every topic the Foxglove layout names (panels' topics and message paths)."""
    doc = json.loads(LAYOUT.read_text())
    topics = set()
    for cfg in doc['configById'].values():
        topics.update(cfg.get('topics', {}))
        image = cfg.get('imageMode', {})
        topics.update(v for k, v in image.items() if k.endswith('Topic') and v)
        topics.update(image.get('annotations', {}))
        for p in cfg.get('paths', []):
            topics.add(re.match(r'(/[A-Za-z0-9_/]+?)\.', p['value']).group(1))
    return topics


# ------------------------------------------------------------- one recorded flight
@pytest.fixture(scope='module')
def flight(tmp_path_factory, repo_root):
    """Fly the short paper_sim of test_graph.py through the bridge, recording every topic."""
    tmp = tmp_path_factory.mktemp('viz_flight')
    scenario = write_short_paper_sim(tmp)
    bag = tmp / 'bag'
    graph = GraphProcess(['--scenario', str(scenario), '--isolated', '--duration', '30',
                          '--bag', str(bag), '--log-dir', str(tmp / 'logs')])
    try:
        code = graph.wait(90.0)
    finally:
        graph.stop()
    assert code == 0, '\n'.join(graph.lines)
    return {'bag': bag, 'scenario': scenario, 'scn': load_scenario(str(scenario)),
            'tmp': tmp}


def _read(bag, topics):
    return [(topic, t, msg) for topic, t, _, msg in read_bag(str(bag), topics)]


def test_the_tf_tree_is_connected(flight):
    parents = {}
    for topic, _, msg in _read(flight['bag'], ['/tf', '/tf_static']):
        for t in msg.transforms:
            parents.setdefault(t.child_frame_id, set()).add(t.header.frame_id)
    assert all(len(p) == 1 for p in parents.values()), parents   # a tree: one parent each
    parent = {c: next(iter(p)) for c, p in parents.items()}

    def chain(frame):
        out = [frame]
        while out[-1] in parent:
            out.append(parent[out[-1]])
            assert len(out) < 20, out
        return out

    assert chain('camera_optical') == ['camera_optical', 'base_link', 'world']
    assert chain('tool_tip') == ['tool_tip', 'base_link', 'world']
    assert chain('force_sensor') == ['force_sensor', 'base_link', 'world']
    assert chain('tag_seen') == ['tag_seen', 'virtual_camera', 'camera_optical', 'base_link',
                                 'world']
    assert chain('surface')[-1] == chain('tag')[-1] == 'world'


def _pose(p, q):
    return np.array([p.x, p.y, p.z]), quat_to_rot([q.w, q.x, q.y, q.z])


def test_world_to_base_link_is_the_ground_truth(flight):
    odom, tf = {}, {}
    for topic, _, msg in _read(flight['bag'], ['/tf', '/ground_truth/odom']):
        if topic == '/ground_truth/odom':
            st = msg.header.stamp
            odom[(st.sec, st.nanosec)] = _pose(msg.pose.pose.position, msg.pose.pose.orientation)
            continue
        for t in msg.transforms:
            if t.child_frame_id == 'base_link':
                st = t.header.stamp
                tf[(st.sec, st.nanosec)] = _pose(t.transform.translation, t.transform.rotation)
    both = sorted(set(odom) & set(tf))
    assert len(both) > 300, (len(odom), len(tf))
    for k in both:
        np.testing.assert_allclose(tf[k][0], odom[k][0], atol=1e-12)
        np.testing.assert_allclose(tf[k][1], odom[k][1], atol=1e-9)


def test_the_vehicle_frames_put_the_tag_where_it_is(flight):
    """The chain world -> base_link (truth) -> camera -> virtual camera -> tag_seen: the tag.

    The vehicle's frames use its own attitude estimate and the configured camera mounting
    (the real one is 0.5 deg off): R_v within 2 deg, the tag within 2 cm.
    """
    scn = flight['scn']
    static, base, chain = {}, {}, []
    for topic, _, msg in _read(flight['bag'], ['/tf', '/tf_static']):
        for t in msg.transforms:
            st = t.header.stamp
            key = (st.sec, st.nanosec)
            edge = Transform(t.header.frame_id, t.child_frame_id, (
                t.transform.translation.x, t.transform.translation.y,
                t.transform.translation.z), (t.transform.rotation.w, t.transform.rotation.x,
                                             t.transform.rotation.y, t.transform.rotation.z))
            if topic == '/tf_static':
                static[t.child_frame_id] = edge
            elif t.child_frame_id == 'base_link':
                base[key] = edge
            else:
                chain.append((key, edge))
    np.testing.assert_allclose(static['tool_tip'].translation, scn.plant.tool_offset_b)
    np.testing.assert_allclose(static['camera_optical'].matrix()[:3, :3], scn.plant.R_c,
                               atol=1e-9)
    times = np.array([k[0] + 1e-9 * k[1] for k in sorted(base)])
    keys = sorted(base)
    virtual = {k: e for k, e in chain if e.child == 'virtual_camera'}
    seen = {k: e for k, e in chain if e.child == 'tag_seen'}
    errors_deg, errors_m = [], []
    for k in sorted(set(virtual) & set(seen)):
        i = int(np.argmin(np.abs(times - (k[0] + 1e-9 * k[1]))))
        w_v = base[keys[i]].matrix() @ static['camera_optical'].matrix() @ virtual[k].matrix()
        errors_deg.append(_rot_angle_deg(w_v[:3, :3].T @ scn.R_v))
        errors_m.append(np.linalg.norm((w_v @ seen[k].matrix())[:3, 3] - scn.tag_center_w))
    assert len(errors_deg) > 200
    assert np.median(errors_deg) < 2.0, np.percentile(errors_deg, [50, 90, 100])
    assert np.median(errors_m) < 0.02, np.percentile(errors_m, [50, 90, 100])


def test_the_markers_carry_the_documented_namespaces(flight):
    seen = {'/sim/markers': set(), '/controller/markers': set()}
    modes, arrows = set(), []
    for topic, _, msg in _read(flight['bag'], list(seen)):
        for m in msg.markers:
            seen[topic].add(m.ns)
            if m.ns == 'mode':
                modes.add(m.text)
            if m.ns == 'contact_force' and m.action == 0:
                arrows.append(np.linalg.norm([m.points[1].x, m.points[1].y, m.points[1].z]))
    assert seen['/sim/markers'] == set(SIM_NAMESPACES)
    assert seen['/controller/markers'] == set(VEHICLE_NAMESPACES)
    assert {'IDLE', 'POSITIONING', 'CONTACT', 'SLIDING'} <= modes
    # While sliding at h* = 5 N the arrow is about 5 N long.
    assert max(arrows) > 4.0 * FORCE_ARROW_M_PER_N, max(arrows)


def test_the_foxglove_layout_names_only_topics_the_graph_published(flight):
    published = {t.name for t in bag_info(str(flight['bag'])).topics}
    missing = layout_topics() - published
    assert not missing, (missing, sorted(published))


def test_uam_eval_renders_the_scene_and_the_report(flight, capsys):
    out = flight['tmp']
    assert eval_main(['--bag', str(flight['bag']), '--scenario', str(flight['scenario']),
                      '--plots', str(out / 'plots'), '--report', str(out / 'report')]) == 0
    text = capsys.readouterr().out
    assert 'report: ' in text
    assert (out / 'plots/scene_3d.png').stat().st_size > 20_000
    page = (out / 'report/index.html').read_text()
    # Self-contained: every image inline, nothing fetched.
    assert re.findall(r'src="([^"]{0,22})', page) == ['data:image/png;base64,'] * 4
    assert 'href=' not in page
    for png in ('report_surface.png', 'report_force.png', 'report_modes.png', 'scene_3d.png'):
        assert (out / 'report' / png).stat().st_size > 5_000
    for word in ('SLIDING', 'trajectory finished', 'paper, proposed', 'h* &plusmn; 1 N'):
        assert word in page, word
