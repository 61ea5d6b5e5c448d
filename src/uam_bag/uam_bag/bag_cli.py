"""``uam-bag``: record, play, inspect and repair rosbag2 (MCAP) flight bags.

    uam-bag record [-o DIR] [TOPIC ...|--all] [--duration S] [--flush-period S]
                   [--ros-args ...]   (e.g. -r __ns:=/uav1: relative TOPICs resolve there)
    uam-bag play DIR [--rate R] [--loop] [--start S] [--topics T ...] [--clock]
    uam-bag info DIR
    uam-bag repair DIR [--force]

Bags are rosbag2 folders (MCAP storage, metadata.yaml version 9, type hashes and offered
QoS stored) that ``ros2 bag info`` / ``ros2 bag play`` accept. SIGINT and SIGTERM close
the bag cleanly; after SIGKILL run ``uam-bag repair DIR``. Ordinary mistakes (missing
folder, corrupt file, unknown topic, bad option) print one line and exit with code 2.
"""

import argparse
import datetime
import math
import signal
import sys
import threading
from typing import List, Optional

from uam_bag.errors import BagError
from uam_bag.reader import bag_info, format_info
from uam_bag.repair import repair_bag

EXIT_USAGE = 2


class _Stop:
    """Set by SIGINT/SIGTERM; polled by the record and play loops."""

    def __init__(self) -> None:
        self.event = threading.Event()

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def __call__(self) -> bool:
        return self.event.is_set()


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'{text!r} must be > 0')
    return value


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f'{text!r} must be >= 0')
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='uam-bag', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    rec = sub.add_parser('record', help='record topics into a new bag folder')
    rec.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record')
    rec.add_argument('--all', '-a', action='store_true', help='record every topic discovered')
    rec.add_argument('--exclude-regex', '-x', default=None, metavar='REGEX',
                     help='do not record the topics whose full name matches REGEX (e.g. '
                     "'^/camera/image_raw$' on a ground station: docs/deploy.md)")
    rec.add_argument('-o', '--output', default=None,
                     help='bag folder to create (default: uam_bag_YYYYmmdd_HHMMSS)')
    rec.add_argument('--duration', type=_positive, default=None, help='stop after S seconds')
    rec.add_argument('--flush-period', type=_positive, default=0.5,
                     help='seconds between flushes: the most a SIGKILL can lose (default 0.5)')
    rec.add_argument('--fsync', action='store_true', help='fsync at every flush')

    play = sub.add_parser('play', help='publish a bag with its timing and QoS')
    play.add_argument('bag', metavar='DIR')
    play.add_argument('--rate', '-r', type=_positive, default=1.0, help='time scale (default 1)')
    play.add_argument('--loop', '-l', action='store_true', help='repeat until stopped')
    play.add_argument('--start', '-s', type=_non_negative, default=0.0,
                      help='skip the first S seconds of the bag')
    play.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                      help='play only these topics')
    play.add_argument('--clock', action='store_true', help='publish /clock with the bag time')
    play.add_argument('--delay', type=_non_negative, default=0.5,
                      help='seconds to wait for subscribers before the first message')

    info = sub.add_parser('info', help='print topics, types, counts and duration')
    info.add_argument('bag', metavar='DIR')

    rep = sub.add_parser('repair', help='recover a bag whose recorder was killed')
    rep.add_argument('bag', metavar='DIR')
    rep.add_argument('--force', action='store_true', help='rewrite even a complete bag')
    return parser


def _spin_until(node, executor, stop: _Stop, deadline: Optional[float]) -> None:
    import time
    while not stop() and (deadline is None or time.monotonic() < deadline):
        executor.spin_once(timeout_sec=0.05)
        if getattr(node, 'error', None) is not None:
            raise node.error


def _record(args: argparse.Namespace, stop: _Stop) -> int:
    import time

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from uam_bag.recorder import Recorder
    from uam_bag.writer import BagWriter
    from uam_common.ros import dds_profile
    from uam_common.ros.node import executor_kind, make_executor

    if not args.all and not args.topics:
        raise BagError(args.output or '.', 'no topics to record: give topic names or --all')
    try:
        executor_kind()
    except ValueError as err:
        raise BagError('environment', str(err)) from None
    out = args.output or datetime.datetime.now().strftime('uam_bag_%Y%m%d_%H%M%S')
    writer = BagWriter(out, flush_period_s=args.flush_period, fsync=args.fsync)
    writer.open()
    node = None
    try:
        dds_profile.prepare()    # a recorder joining must not stall the vehicle's writers
        rclpy.init(args=['uam-bag', *args.ros_args],
                   signal_handler_options=SignalHandlerOptions.NO)
        node = Recorder(writer, args.topics, all_topics=args.all, exclude=args.exclude_regex)
        executor = make_executor()   # the nodes' executor (UAM_EXECUTOR)
        executor.add_node(node)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        print(f'recording into {out} (Ctrl-C to stop)', file=sys.stderr)
        _spin_until(node, executor, stop, deadline)
    finally:
        try:
            writer.close()
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    total = sum(writer.counts.values())
    print(f'wrote {total} messages on {len(writer.counts)} topics to {out}', file=sys.stderr)
    return 0


def _play(args: argparse.Namespace, stop: _Stop) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from uam_bag.player import Player
    from uam_common.ros import dds_profile

    bag_info(args.bag)  # fail on a bad bag before starting ROS
    dds_profile.prepare()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = Player(args.bag, rate=args.rate, loop=args.loop, start_s=args.start,
                      topics=args.topics, clock=args.clock, delay_s=args.delay)
        count = node.run(stop)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    print(f'published {count} messages', file=sys.stderr)
    return 0


def _info(args: argparse.Namespace, stop: _Stop) -> int:
    print(format_info(bag_info(args.bag)))
    return 0


def _repair(args: argparse.Namespace, stop: _Stop) -> int:
    report = repair_bag(args.bag, force=args.force)
    print(f'{report.path}: recovered {report.messages} messages '
          f'({", ".join(f"{t} {n}" for t, n in sorted(report.topics.items()))}) '
          f'from {report.chunks} chunks; dropped {report.bytes_dropped} bytes '
          f'({report.problem or "file was complete"}); damaged file kept as {report.backup}')
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    """Run ``uam-bag``; return the exit code (0 ok, 2 ordinary mistake)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    args = _parser().parse_args(argv[:len(argv) - len(ros_args)])
    args.ros_args = ros_args          # record: e.g. -r __ns:=/uav1 (uam-graph --namespace)
    stop = _Stop()
    stop.install()
    handler = {'record': _record, 'play': _play, 'info': _info, 'repair': _repair}
    try:
        return handler[args.command](args, stop)
    except BagError as err:
        print(f'uam-bag {args.command}: error: {err}', file=sys.stderr)
        return EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())
