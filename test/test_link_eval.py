"""The ground-link judgements on synthetic bags and lines (no namespaces, no root needed).

``uam_sim.eval.link_eval.frame_gaps`` counts, per topic, the camera frames of the flight
without a message of their stamp and the longest run of them; ``cmd_latencies`` pairs each
image stamp with its first ``cmd/force``. ``ground_station``'s echo lines carry what the
ground test reads back.
"""

from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo
from uam_bag.errors import BagError
from uam_bag.ros_qos import to_bag_qos
from uam_bag.writer import BagWriter
from uam_common.ros.conversions import sec_to_stamp
from uam_common.ros.qos import RELIABLE
from uam_sim.bringup.ground_station import fcu_line, mode_line
from uam_sim.eval.link_eval import block_quantiles, cmd_latencies, frame_gaps, split_latency

T0_S, PERIOD_S, FRAMES = 1000.0, 0.02, 200
CMD_HOLE = range(60, 67)          # 7 frames in a row without a command
MOMENT_HOLES = (30, 90)           # two single frames without moments
LATENCY_S = 0.008


def _write(path, with_cmd: bool = True) -> None:
    qos = [to_bag_qos(RELIABLE)]
    records = []
    with BagWriter(path) as w:
        conns = {name: w.add_topic(name, typ, qos) for name, typ in (
            ('/camera/camera_info', 'sensor_msgs/msg/CameraInfo'),
            ('/cmd/force', 'geometry_msgs/msg/Vector3Stamped'),
            ('/image_moments', 'geometry_msgs/msg/Vector3Stamped'))}
        for i in range(FRAMES):
            t = T0_S + i * PERIOD_S
            info = CameraInfo()
            info.header.stamp = sec_to_stamp(t)
            records.append((t, '/camera/camera_info', info))
            v = Vector3Stamped()
            v.header.stamp = sec_to_stamp(t)
            if i not in MOMENT_HOLES:
                records.append((t + LATENCY_S / 2, '/image_moments', v))
            # commands from frame 10 on (the flight), the hole, and frame 190 the last
            if with_cmd and 10 <= i <= 190 and i not in CMD_HOLE:
                records.append((t + LATENCY_S * (3 if i == 100 else 1), '/cmd/force', v))
                if i == 120:        # a repeated stamp (a blind command): first one counts
                    records.append((t + 0.3, '/cmd/force', v))
        for t, name, msg in sorted(records, key=lambda r: r[0]):
            w.write(conns[name], int(round(t * 1e9)), serialize_message(msg))


def test_frame_gaps_count_the_frames_of_the_flight_without_a_message(tmp_path):
    _write(tmp_path / 'bag')
    gaps = frame_gaps(str(tmp_path / 'bag'))
    cmd, moments = gaps['/cmd/force'], gaps['/image_moments']
    assert cmd['frames'] == moments['frames'] == 181          # frames 10..190
    assert cmd['missing'] == len(CMD_HOLE) and cmd['run'] == len(CMD_HOLE)
    assert cmd['stamp_gap_s'] == pytest.approx((len(CMD_HOLE) + 1) * PERIOD_S, abs=1e-6)
    assert moments['missing'] == 2 and moments['run'] == 1
    assert moments['stamp_gap_s'] == pytest.approx(2 * PERIOD_S, abs=1e-6)
    assert cmd['camera_gap_s'] == pytest.approx(PERIOD_S, abs=1e-6)


def test_cmd_latencies_take_the_first_command_of_each_stamp(tmp_path):
    _write(tmp_path / 'bag')
    stamps, lat = cmd_latencies(str(tmp_path / 'bag'))
    assert len(stamps) == 181 - len(CMD_HOLE)
    assert stamps[0] == pytest.approx(T0_S + 10 * PERIOD_S)
    assert np.max(lat) == pytest.approx(3 * LATENCY_S * 1e3, abs=1e-3)   # not the 0.3 s one
    assert np.median(lat) == pytest.approx(LATENCY_S * 1e3, abs=1e-3)


def test_split_latency_by_the_link_windows():
    """Images stamped in a window (or up to after_s past its end) apart from the rest."""
    stamps = np.arange(0.0, 10.0, 0.5)
    lat = np.arange(stamps.size, dtype=float)       # ms: the index, to see which went where
    inside, rest = split_latency(stamps, lat, [(2.0, 3.0), (6.0, 6.5)], after_s=0.5)
    np.testing.assert_array_equal(inside, [4, 5, 6, 7, 12, 13, 14])
    np.testing.assert_array_equal(rest, sorted(set(range(20)) - {4, 5, 6, 7, 12, 13, 14}))
    inside, rest = split_latency(stamps, lat, [(2.0, 3.0)], after_s=0.0)
    np.testing.assert_array_equal(inside, [4, 5, 6])
    inside, rest = split_latency(stamps, lat, [])
    assert inside.size == 0 and rest.size == stamps.size


def test_block_quantiles_follow_the_windows_not_a_burst():
    """Every block in the windows slower: its median moves; one burst elsewhere: it does not."""
    stamps = np.arange(0.0, 40.0, 0.02)              # 50 images a second
    lat = np.full(stamps.shape, 10.0)
    windows = [(10.0, 14.0), (18.0, 22.0)]
    slow = ((stamps >= 10.0) & (stamps < 14.0)) | ((stamps >= 18.0) & (stamps < 22.0))
    lat[slow] += 10.0
    lat[(stamps >= 30.0) & (stamps < 30.5)] = 500.0  # a burst outside them
    inside, around = block_quantiles(stamps, lat, windows, after_s=0.0, reach_s=10.0)
    assert inside.size == 4 and np.median(inside) == 20.0     # 2 s blocks of the 2 x 4 s
    assert around.size == 12 and np.median(around) == 10.0    # 0-10, 14-18, 22-32 s
    assert around.max() == 500.0
    inside, around = block_quantiles(stamps, lat, [(10.0, 14.0)], after_s=3.0, reach_s=4.0)
    assert inside.size == 4 and around.size == 4      # 6-10 and 17-21 s around 10-17 s
    inside, around = block_quantiles(stamps[::50], lat[::50], windows, after_s=0.0)
    assert inside.size == 0 and around.size == 0       # 2 images a block: too few


def test_a_bag_without_commands_is_refused(tmp_path):
    _write(tmp_path / 'bag', with_cmd=False)
    with pytest.raises(BagError, match='no cmd/force'):
        frame_gaps(str(tmp_path / 'bag'))


def test_ground_station_lines():
    assert mode_line(12.5, 'SLIDING: CONTACT -> SLIDING: x') == \
        'rx 12.500 mode SLIDING: CONTACT -> SLIDING: x'
    assert fcu_line(3.0, '{"mode": "OFFBOARD", "armed": true, "link_alive": true}') == \
        'rx 3.000 fcu OFFBOARD armed=1 link=1'
    assert fcu_line(3.0, 'not json') == 'rx 3.000 fcu ? armed=? link=?'
