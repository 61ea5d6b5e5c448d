"""Tests of the flight-bag tools: writer, reader, repair, recorder, player, uam-bag."""

import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from node_harness import spin_until
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Image
from std_msgs.msg import String
from uam_bag import bag_cli
from uam_bag.errors import BagError
from uam_bag.player import Player
from uam_bag.reader import bag_info, format_info, read_bag, read_raw
from uam_bag.recorder import Recorder
from uam_bag.repair import repair_bag, scan_mcap
from uam_bag.ros_qos import to_bag_qos
from uam_bag.writer import BagWriter
from uam_common.ros.qos import LATCHED, RELIABLE, SENSOR
import yaml

STORE = get_typestore(Stores.ROS2_JAZZY)
STRING = 'std_msgs/msg/String'
REPO = Path(__file__).resolve().parents[1]


def _string(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types[STRING](data=text), STRING))


def _write_strings(path: Path, n: int, flush_period_s: float = 0.5) -> None:
    with BagWriter(path, flush_period_s=flush_period_s) as writer:
        conn = writer.add_topic('/chatter', STRING, [to_bag_qos(RELIABLE)])
        for k in range(n):
            writer.write(conn, 1_000_000_000 + k * 10_000_000, _string(f'm{k}'))


def _domain() -> int:
    return random.SystemRandom().randint(100, 230)


# -- writer and reader ---------------------------------------------------------------------------
def test_writer_bag_reads_back_with_rosbags(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as writer:
        c1 = writer.add_topic('/chatter', STRING, [to_bag_qos(RELIABLE)])
        c2 = writer.add_topic('/controller/mode', STRING, [to_bag_qos(LATCHED)])
        for k in range(50):
            writer.write(c1, 10**9 + k * 10**7, _string(f'm{k}'))
        writer.write(c2, 10**9 + 5, _string('IDLE'))
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == 51
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert topics['/chatter']['topic_metadata']['type_description_hash'] == \
        STORE.hash_rihs01(STRING)
    mode_qos = topics['/controller/mode']['topic_metadata']['offered_qos_profiles'][0]
    assert mode_qos['durability'] == 'transient_local'
    assert mode_qos['reliability'] == 'reliable'

    with Reader(path) as reader:
        assert {c.topic for c in reader.connections} == {'/chatter', '/controller/mode'}
        texts = [STORE.deserialize_cdr(data, STRING).data
                 for _, _, data in reader.messages()]
    assert texts[0] == 'm0' and 'IDLE' in texts and len(texts) == 51

    info = bag_info(path)
    assert info.message_count == 51
    assert info.duration_s == pytest.approx(0.49, abs=1e-9)
    assert {t.name: t.count for t in info.topics} == {'/chatter': 50, '/controller/mode': 1}
    text = format_info(info)
    assert '/controller/mode' in text and 'transient_local' in text and '0.490 s' in text
    decoded = list(read_bag(path, topics=['chatter']))
    assert [m.data for _, _, _, m in decoded] == [f'm{k}' for k in range(50)]


def test_images_larger_than_a_chunk_are_kept_whole(tmp_path):
    path = tmp_path / 'img'
    img = STORE.types['sensor_msgs/msg/Image']
    data = []
    with BagWriter(path) as writer:
        conn = writer.add_topic('/camera/image_raw', 'sensor_msgs/msg/Image',
                                [to_bag_qos(SENSOR)])
        rng = np.random.default_rng(0)
        for k in range(3):
            pixels = rng.integers(0, 255, 640 * 480 * 3 * 2, dtype=np.uint8)  # 1.8 MB
            msg = img(header=STORE.types['std_msgs/msg/Header'](
                stamp=STORE.types['builtin_interfaces/msg/Time'](sec=k, nanosec=0),
                frame_id='camera'), height=960, width=640, encoding='rgb8', is_bigendian=0,
                step=1920, data=pixels)
            raw = bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/Image'))
            data.append(raw)
            writer.write(conn, 10**9 * (k + 1), raw)
    assert [r.data for r in read_raw(path)] == data


def test_writer_refuses_bad_output_at_start(tmp_path):
    existing = tmp_path / 'exists'
    existing.mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(existing)
    with pytest.raises(BagError, match='parent folder .* does not exist'):
        BagWriter(tmp_path / 'no' / 'such' / 'bag')
    with pytest.raises(BagError, match='MiB free'):
        BagWriter(tmp_path / 'big', min_free_bytes=2**62)
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / 'locked'
        locked.mkdir(mode=0o500)
        with pytest.raises(BagError, match='not writable'):
            BagWriter(locked / 'bag')
    with BagWriter(tmp_path / 'ok') as writer:
        with pytest.raises(BagError, match='not a ROS 2 Jazzy'):
            writer.add_topic('/x', 'my_pkg/msg/Unknown')


def test_reader_errors_name_the_file(tmp_path):
    with pytest.raises(BagError, match='does not exist'):
        bag_info(tmp_path / 'missing')
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagError, match='no metadata.yaml'):
        bag_info(empty)
    path = tmp_path / 'bag'
    _write_strings(path, 20)
    with pytest.raises(BagError, match='/nope not in the bag'):
        list(read_bag(path, ['nope']))
    # A corrupt MCAP under a valid metadata.yaml.
    mcap = path / 'bag.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match='bag') as info:
        bag_info(path)
    assert 'repair' in str(info.value)
    mcap.write_bytes(b'garbage' * 20)
    with pytest.raises(BagError, match=str(path)):
        bag_info(path)


# -- repair --------------------------------------------------------------------------------
def test_repair_recovers_complete_chunks_of_a_truncated_file(tmp_path):
    path = tmp_path / 'bag'
    # 10 ms between messages, a flush every 50 messages (clock advanced by hand).
    fake = {'t': 0.0}
    writer = BagWriter(path, flush_period_s=0.5, clock=lambda: fake['t']).open()
    conn = writer.add_topic('/chatter', STRING, [to_bag_qos(RELIABLE)])
    for k in range(230):
        fake['t'] = 0.01 * (k + 1)
        writer.write(conn, 10**9 + k * 10**7, _string(f'm{k}'))
    writer._writer.storage.bio.flush()  # the state a SIGKILL leaves: no summary, no footer
    mcap = path / 'bag.mcap'
    flushed = mcap.read_bytes()
    writer._writer.storage.bio.close()
    # Cut in the middle of the last flushed chunk too.
    mcap.write_bytes(flushed[:-100])
    scan = scan_mcap(mcap)
    assert not scan.complete and 'truncated' in scan.problem
    with pytest.raises(BagError, match='repair'):
        bag_info(path)
    report = repair_bag(path)
    assert report.messages == len(scan.messages)
    assert report.bytes_dropped > 0
    texts = [m.data for _, _, _, m in read_bag(path)]
    assert texts == [f'm{k}' for k in range(len(texts))]
    # At most the last chunk (one flush period = 0.5 s = 50 messages) and the cut one lost.
    assert 230 - len(texts) <= 100
    assert Path(report.backup).is_file()
    with Reader(path) as reader:
        conn = reader.connections[0]
        assert conn.digest == STORE.hash_rihs01(STRING)
        assert conn.ext.offered_qos_profiles[0].depth == RELIABLE.depth
    with pytest.raises(BagError, match='nothing to repair'):
        repair_bag(path)


def test_repair_refuses_what_it_cannot_fix(tmp_path):
    with pytest.raises(BagError, match='does not exist'):
        repair_bag(tmp_path / 'missing')
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagError, match='no .mcap'):
        repair_bag(empty)
    (empty / 'empty.mcap').write_bytes(b'not an mcap file at all, just text')
    with pytest.raises(BagError, match='not an MCAP file'):
        repair_bag(empty)


def test_writer_survives_sigkill_of_its_process(tmp_path):
    """A process writing with BagWriter is killed; the repaired bag loses at most ~1 s."""
    path = tmp_path / 'killed'
    code = (
        'import sys, time\n'
        'from rosbags.typesys import get_typestore, Stores\n'
        'from uam_bag.writer import BagWriter\n'
        'ts = get_typestore(Stores.ROS2_JAZZY)\n'
        'S = ts.types["std_msgs/msg/String"]\n'
        'w = BagWriter(sys.argv[1], flush_period_s=0.5).open()\n'
        'c = w.add_topic("/chatter", "std_msgs/msg/String")\n'
        'k = 0\n'
        'while True:\n'
        '    w.write(c, time.time_ns(), bytes(ts.serialize_cdr(S(data=str(k)), '
        '"std_msgs/msg/String")))\n'
        '    print(k, time.time_ns(), flush=True)\n'
        '    k += 1\n'
        '    time.sleep(0.01)\n')
    proc = subprocess.Popen([sys.executable, '-c', code, str(path)], stdout=subprocess.PIPE,
                            text=True)
    time.sleep(2.5)
    proc.send_signal(signal.SIGKILL)
    out, _ = proc.communicate(timeout=10)
    kill_ns = time.time_ns()
    written = [tuple(int(v) for v in line.split()) for line in out.splitlines()]
    assert len(written) > 50
    repair_bag(path)
    got = [(int(m.data), t) for _, t, _, m in read_bag(path)]
    assert [k for k, _ in got] == list(range(len(got)))
    # Lost: at most the last second the process wrote (its own timeline: a loaded machine
    # may starve it before the kill).
    assert written[-1][1] - got[-1][1] < 1.0e9
    assert kill_ns >= written[-1][1]


# -- nodes ----------------------------------------------------------------------------------------
class _Graph:
    """A private context on a random domain with one executor spun by the test."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=_domain())
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, predicate, timeout_s: float) -> bool:
        return spin_until(self.executor, predicate, timeout_s)

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


TOPICS = {'/chatter': (String, RELIABLE), '/controller/mode': (String, LATCHED),
          '/image_moments': (Vector3Stamped, RELIABLE),
          '/camera/image_raw': (Image, SENSOR), '/contact_wrench': (WrenchStamped, RELIABLE)}


def _messages(k: int):
    img = Image(height=24, width=32, encoding='mono8', step=32)
    img.data = bytes([(k * 7 + i) % 256 for i in range(24 * 32)])
    img.header.stamp.sec = k
    v = Vector3Stamped()
    v.header.stamp.sec, v.header.frame_id = k, 'virtual_camera'
    v.vector.x, v.vector.y, v.vector.z = 0.01 * k, -0.02 * k, 0.35
    w = WrenchStamped()
    w.wrench.force.z = 0.5 + 0.01 * k
    return {'/chatter': String(data=f'm{k}'), '/image_moments': v,
            '/camera/image_raw': img, '/contact_wrench': w}


def _raw_by_topic(path):
    out = {}
    for rec in read_raw(path):
        out.setdefault(rec.topic, []).append(rec.data)
    return out


def test_record_play_record_is_byte_identical(tmp_path):
    graph = _Graph()
    try:
        source = graph.add(rclpy.create_node('source', context=graph.context))
        pubs = {t: source.create_publisher(cls, t, qos) for t, (cls, qos) in TOPICS.items()}
        pubs['/controller/mode'].publish(String(data='POSITIONING'))  # before the recorder
        bag1 = BagWriter(tmp_path / 'first', flush_period_s=0.2).open()
        rec1 = graph.add(Recorder(bag1, list(TOPICS), context=graph.context,
                                  discovery_period_s=0.1))
        assert graph.spin_until(lambda: len(rec1.subscribed) == len(TOPICS)
                                and all(p.get_subscription_count() for p in pubs.values()),
                                10.0), rec1.subscribed
        for k in range(20):
            for topic, msg in _messages(k).items():
                pubs[topic].publish(msg)
            graph.spin_until(lambda: False, 0.02)
        assert graph.spin_until(lambda: rec1.counts.get('/chatter', 0) == 20
                                and rec1.counts.get('/camera/image_raw', 0) == 20, 5.0)
        graph.spin_until(lambda: False, 0.2)
        bag1.close()
        graph.executor.remove_node(source)
        graph.nodes.remove(source)
        source.destroy_node()

        first = _raw_by_topic(tmp_path / 'first')
        assert set(first) == set(TOPICS)
        assert all(len(first[t]) == 20 for t in TOPICS if t != '/controller/mode')
        assert len(first['/controller/mode']) == 1

        bag2 = BagWriter(tmp_path / 'second', flush_period_s=0.2).open()
        player = Player(tmp_path / 'first', rate=2.0, delay_s=0.0, context=graph.context)
        rec2 = graph.add(Recorder(bag2, list(TOPICS), context=graph.context,
                                  discovery_period_s=0.1))
        latched = player.get_publishers_info_by_topic('/controller/mode')[0].qos_profile
        assert latched.durability == LATCHED.durability
        assert graph.spin_until(lambda: len(rec2.subscribed) == len(TOPICS)
                                and all(p.get_subscription_count()
                                        for p in player._pubs.values()), 10.0)
        thread = threading.Thread(target=player.run)
        thread.start()
        graph.spin_until(lambda: not thread.is_alive(), 10.0)
        thread.join()
        assert player.published == 81
        assert graph.spin_until(lambda: sum(rec2.counts.values()) == 81, 5.0), rec2.counts
        bag2.close()
        player.destroy_node()
    finally:
        graph.close()
    second = _raw_by_topic(tmp_path / 'second')
    assert second == first
    info = bag_info(tmp_path / 'second')
    mode = next(t for t in info.topics if t.name == '/controller/mode')
    assert mode.qos[0].durability.name == 'TRANSIENT_LOCAL'


def test_player_options_are_validated(tmp_path):
    path = tmp_path / 'bag'
    _write_strings(path, 10)
    graph = _Graph()
    try:
        with pytest.raises(BagError, match='rate'):
            Player(path, rate=0.0, context=graph.context)
        with pytest.raises(BagError, match='past the end'):
            Player(path, start_s=5.0, context=graph.context)
        with pytest.raises(BagError, match='/other not in the bag'):
            Player(path, topics=['other'], context=graph.context)
        player = Player(path, rate=10.0, start_s=0.05, delay_s=0.0, context=graph.context)
        assert player.run() == 5  # messages at 0.05 .. 0.09 s
        player.destroy_node()
    finally:
        graph.close()


# -- the command line ----------------------------------------------------------------------------
def _cli(*args, env=None, timeout=60):
    return subprocess.run([sys.executable, '-m', 'uam_bag.bag_cli', *args],
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_cli_ordinary_mistakes_are_one_line_and_exit_2(tmp_path):
    for args in (['info', str(tmp_path / 'missing')], ['play', str(tmp_path / 'missing')],
                 ['repair', str(tmp_path / 'missing')]):
        proc = _cli(*args)
        assert proc.returncode == 2, proc.stderr
        assert 'Traceback' not in proc.stderr
        assert 'does not exist' in proc.stderr and 'missing' in proc.stderr
    assert bag_cli.main(['record', '-o', str(tmp_path / 'x')]) == 2  # no topics
    assert not (tmp_path / 'x').exists()
    path = tmp_path / 'bag'
    _write_strings(path, 5)
    assert bag_cli.main(['record', '-o', str(path), '--all']) == 2  # exists
    assert bag_cli.main(['info', str(path)]) == 0


def test_cli_record_sigterm_closes_and_sigkill_is_repairable(tmp_path):
    """``uam-bag record`` as a subprocess: SIGTERM closes the bag; after SIGKILL, repair."""
    domain = _domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('talker', context=context)
    pub = node.create_publisher(String, 'chatter', RELIABLE)
    try:
        for sig, name in ((signal.SIGTERM, 'term'), (signal.SIGKILL, 'kill')):
            out = tmp_path / name
            proc = subprocess.Popen([sys.executable, '-m', 'uam_bag.bag_cli', 'record', '-o',
                                     str(out), '/chatter', '--flush-period', '0.5'],
                                    env=env, stderr=subprocess.PIPE, text=True)
            deadline = time.monotonic() + 20.0
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert pub.get_subscription_count() > 0, 'recorder never subscribed'
            sent = []
            t_end = time.monotonic() + (2.0 if sig == signal.SIGKILL else 1.0)
            k = 0
            while time.monotonic() < t_end:
                pub.publish(String(data=str(k)))
                sent.append((k, time.monotonic()))
                k += 1
                time.sleep(0.02)
            kill_time = time.monotonic()
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=20)
            if sig == signal.SIGTERM:
                assert proc.returncode == 0, err
                assert 'wrote' in err
            else:
                assert proc.returncode == -signal.SIGKILL
                with pytest.raises(BagError, match='repair'):
                    bag_info(out)
                report = _cli('repair', str(out))
                assert report.returncode == 0, report.stderr
            got = [int(m.data) for _, _, _, m in read_bag(out)]
            assert got == list(range(got[0], got[0] + len(got))), 'gap or reorder'
            lost_tail = [k for k, t in sent if k > got[-1]]
            if sig == signal.SIGTERM:
                assert not lost_tail
            else:
                # At most the last second before the kill is lost.
                assert all(kill_time - t < 1.0 for k, t in sent if k in lost_tail)
            info = _cli('info', str(out))
            assert info.returncode == 0 and '/chatter' in info.stdout
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_player_clock_loop_and_latched_replay(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as writer:
        chatter = writer.add_topic('/chatter', STRING, [to_bag_qos(RELIABLE)])
        mode = writer.add_topic('/controller/mode', STRING, [to_bag_qos(LATCHED)])
        writer.write(mode, 5 * 10**9, _string('SLIDING'))
        for k in range(10):
            writer.write(chatter, 5 * 10**9 + k * 10**7, _string(f'm{k}'))
    graph = _Graph()
    try:
        from rosgraph_msgs.msg import Clock
        probe = graph.add(rclpy.create_node('probe', context=graph.context))
        clocks = []
        probe.create_subscription(Clock, '/clock', lambda m: clocks.append(
            m.clock.sec * 10**9 + m.clock.nanosec), 10)
        player = Player(path, clock=True, loop=True, delay_s=0.0, rate=1.0,
                        context=graph.context)
        assert graph.spin_until(lambda: player._clock_pub.get_subscription_count() > 0, 10.0)
        thread = threading.Thread(target=player.run, args=(lambda: player.published >= 33,))
        thread.start()
        graph.spin_until(lambda: not thread.is_alive(), 10.0)
        thread.join()
        assert player.published == 33  # looped: 11 messages per pass
        assert graph.spin_until(lambda: len(clocks) > 10, 2.0)
        assert all(5 * 10**9 <= c <= 5 * 10**9 + 10**8 for c in clocks)
        # A subscriber that joins after the replay still gets the latched mode.
        got = []
        probe.create_subscription(String, '/controller/mode', lambda m: got.append(m.data),
                                  LATCHED)
        assert graph.spin_until(lambda: got == ['SLIDING'], 5.0), got
        player.destroy_node()
    finally:
        graph.close()


def test_recorder_all_topics_skips_hidden_excluded_and_unknown_types(tmp_path):
    graph = _Graph()
    try:
        source = graph.add(rclpy.create_node('source', namespace='uam', context=graph.context))
        pub = source.create_publisher(Vector3Stamped, 'image_moments', RELIABLE)
        image_pub = source.create_publisher(Vector3Stamped, 'camera/image_raw', RELIABLE)
        writer = BagWriter(tmp_path / 'all', flush_period_s=0.2).open()
        rec = graph.add(Recorder(writer, all_topics=True, context=graph.context,
                                 discovery_period_s=0.1, exclude='/camera/image_raw$'))
        assert graph.spin_until(lambda: '/uam/image_moments' in rec.subscribed
                                and pub.get_subscription_count() > 0, 10.0), rec.subscribed
        assert '/uam/camera/image_raw' not in rec.subscribed    # excluded: never subscribed
        assert image_pub.get_subscription_count() == 0
        for k in range(5):
            msg = Vector3Stamped()
            msg.vector.x = float(k)
            pub.publish(msg)
        assert graph.spin_until(lambda: rec.counts.get('/uam/image_moments') == 5, 5.0)
        assert '/rosout' not in rec.subscribed and '/parameter_events' not in rec.subscribed
        writer.close()
    finally:
        graph.close()
    xs = [m.vector.x for _, _, _, m in read_bag(tmp_path / 'all', ['/uam/image_moments'])]
    assert xs == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_pure_modules_import_without_rclpy():
    code = ('import sys\n'
            'for name in ("rclpy", "std_msgs", "geometry_msgs", "sensor_msgs"):\n'
            '    sys.modules[name] = None\n'
            'import uam_bag.writer, uam_bag.reader, uam_bag.repair\n'
            'import uam_control.teach\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_bag_tools_need_no_simulator():
    """uam_bag (CLI, recorder, player included) never imports the simulator, OpenCV or plots."""
    code = ('import sys\n'
            'for name in ("cv2", "matplotlib", "uam_sim", "uam_perception", "uam_control"):\n'
            '    sys.modules[name] = None\n'
            'import uam_bag, uam_bag.bag_cli, uam_bag.recorder, uam_bag.player\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


class _FullDisk:
    """A file object whose writes fail as on a full disk."""

    def __init__(self, real) -> None:
        self._real = real

    def write(self, data):
        raise OSError(28, 'No space left on device')

    def __getattr__(self, name):
        return getattr(self._real, name)


def test_full_disk_during_recording_is_a_clear_error(tmp_path):
    writer = BagWriter(tmp_path / 'full').open()
    conn = writer.add_topic('/chatter', STRING)
    writer.write(conn, 10**9, _string('before'))
    writer.flush()
    storage = writer._writer.storage
    storage.bio = _FullDisk(storage.bio)
    writer.write(conn, 2 * 10**9, _string('after'))
    with pytest.raises(BagError, match='No space left on device') as info:
        writer.flush()
    assert str(tmp_path / 'full') in str(info.value)
    storage.bio._real.close()
    # What was flushed before the failure is still recoverable.
    report = repair_bag(tmp_path / 'full')
    assert report.messages == 1


def test_cli_record_duration_then_info_and_play_of_an_empty_bag(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(_domain()))
    out = tmp_path / 'short'
    t0 = time.monotonic()
    proc = _cli('record', '-o', str(out), '--duration', '1', '/nobody_publishes_this',
                env=env)
    assert proc.returncode == 0, proc.stderr
    assert time.monotonic() - t0 < 30.0
    assert bag_info(out).message_count == 0
    play = _cli('play', str(out), env=env)
    assert play.returncode == 2 and 'holds no messages' in play.stderr
    assert 'Traceback' not in play.stderr
