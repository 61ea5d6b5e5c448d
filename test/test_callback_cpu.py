"""Per-callback CPU accounting of a node process (uam_common.ros.callback_cpu, issue 20)."""

import time

from uam_common.ros.callback_cpu import CallbackCpu, diff, read_snapshots


class _Entity:
    def __init__(self, callback, **attrs) -> None:
        self.callback = callback
        for k, v in attrs.items():
            setattr(self, k, v)


class _Node:
    """What CallbackCpu reads of an rclpy node: its name and entity lists."""

    def __init__(self) -> None:
        self.got = []
        self.subscriptions = [_Entity(self._busy, topic_name='/camera/image_raw')]
        self.timers = [_Entity(lambda: self.got.append('tick'), timer_period_ns=20_000_000)]
        self.services = [_Entity(lambda req, resp: resp, srv_name='/start')]

    def get_name(self) -> str:
        return 'tag_detector'

    def _busy(self, msg) -> None:
        t0 = time.thread_time()
        while time.thread_time() - t0 < 0.02:
            pass
        self.got.append(msg)


def test_wrapped_callbacks_count_their_cpu_and_calls(tmp_path):
    node = _Node()
    acct = CallbackCpu(str(tmp_path), 'onboard', period_s=3600.0)
    assert acct.wrap(node) == 3
    before = acct.snapshot()
    for i in range(3):
        node.subscriptions[0].callback(i)
    node.timers[0].callback()
    assert node.services[0].callback('req', 'resp') == 'resp'   # results pass through
    assert node.got == [0, 1, 2, 'tick']
    acct.write()
    (snap,) = read_snapshots(str(tmp_path))
    assert snap['process'] == 'onboard'
    d = diff(before, snap)
    cpu_s, calls = d['callbacks']['tag_detector sub /camera/image_raw']
    assert calls == 3 and cpu_s >= 0.06
    assert d['callbacks']['tag_detector timer 0 0.02s'][1] == 1
    assert d['callbacks']['tag_detector srv /start'][1] == 1
    assert d['process_cpu_s'] >= cpu_s


def test_a_raising_callback_is_still_counted(tmp_path):
    acct = CallbackCpu(str(tmp_path), 'x', period_s=3600.0)
    node = _Node()

    def bad(msg):
        raise ValueError('bad')
    node.subscriptions[0].callback = bad
    acct.wrap(node)
    try:
        node.subscriptions[0].callback(1)
    except ValueError:
        pass
    assert acct.counts['tag_detector sub /camera/image_raw'][1] == 1


def test_snapshots_are_written_at_most_once_per_period(tmp_path):
    acct = CallbackCpu(str(tmp_path), 'x', period_s=3600.0)
    node = _Node()
    acct.wrap(node)
    node.timers[0].callback()           # the first call writes (nothing written yet)
    first = read_snapshots(str(tmp_path))[0]
    node.timers[0].callback()
    assert read_snapshots(str(tmp_path))[0] == first


def test_a_nodes_input_wake_is_counted_too(tmp_path):
    """The bridge's input wake-up (uam_common.ros.input_wake) runs outside timers and subs."""
    node = _Node()
    node.input_wake = _Entity(None, fd=7)
    node.input_wake.serve = lambda: node.got.append('served') or True
    acct = CallbackCpu(str(tmp_path), 'onboard', period_s=3600.0)
    assert acct.wrap(node) == 4
    assert node.input_wake.serve() is True
    assert node.got == ['served']
    assert acct.counts['tag_detector wake input'][1] == 1
