"""The ground station's side of a flight: the operator's ``MissionClient`` and a listener.

    python -m uam_sim.bringup.ground_station [--role mission|echo] [--start-on-stdin]
                                             [--timeout S] [--domain N]

Run on the ground host (docs/deploy.md), against a vehicle whose graph came up with
``uam-graph --no-start`` (or ``ros2 launch``), the two hosts joined by the radio link:

- ``--role echo``: a ``ros2 topic echo``-style listener of ``controller/mode`` and
  ``fcu/state`` (reliable + transient local, as they are published): one line per message
  received, ``rx <t> mode <text>`` and ``rx <t> fcu <mode> armed=<0|1> link=<0|1>``, with
  ``t`` the ``CLOCK_MONOTONIC`` time of its arrival (one clock for every network namespace
  of a machine, so a test can put it beside the moment the link came back);
- ``--role mission`` (default): the same lines, plus the operator's verbs through the public
  ``MissionClient``: it waits until the vehicle is ready (bridge services, the autopilot
  link, the controller), prints ``ground ready``, then (with ``--start-on-stdin``, once a
  line ``start`` arrives on stdin; otherwise at once) calls ``controller/start`` and
  waits for DONE: ``ground started: <answer>``, ``ground done <t>``, or
  ``ground error <reason>`` (exit 1). Arming and offboard stay with the vehicle's
  supervisor here (``uam-graph --no-start`` does them and confirms each COMMAND_ACK).

Both run until SIGINT / SIGTERM (or ``--timeout``), after the mission too, so that what the
ground sees after it is still printed. Exit 0 unless the mission failed.
"""

import argparse
import json
import signal
import sys
import threading
import time
from typing import Optional, Sequence

from uam_common.modes import Mode

EXIT_OK, EXIT_FAILED = 0, 1


def _say(text: str) -> None:
    sys.stdout.write(text + '\n')
    sys.stdout.flush()


def fcu_line(t: float, data: str) -> str:
    """Return the echo line of one ``fcu/state`` message (JSON) received at ``t``."""
    try:
        state = json.loads(data)
    except ValueError:
        state = None
    if not isinstance(state, dict):
        return f'rx {t:.3f} fcu ? armed=? link=?'
    return (f'rx {t:.3f} fcu {state.get("mode") or "?"} armed={int(bool(state.get("armed")))}'
            f' link={int(bool(state.get("link_alive")))}')


def mode_line(t: float, data: str) -> str:
    """Return the echo line of one ``controller/mode`` message received at ``t``."""
    return f'rx {t:.3f} mode {data}'


def _build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='ground_station', description=__doc__.split('\n\n')[0])
    ap.add_argument('--role', choices=('mission', 'echo'), default='mission')
    ap.add_argument('--start-on-stdin', action='store_true',
                    help='call controller/start only once a line "start" arrives on stdin')
    ap.add_argument('--timeout', type=float, default=600.0,
                    help='stop after S seconds at most (default 600)')
    ap.add_argument('--ready-timeout', type=float, default=60.0,
                    help='seconds to wait for the vehicle to be ready and for each verb')
    ap.add_argument('--mission-timeout', type=float, default=180.0,
                    help='seconds to wait for DONE after controller/start')
    ap.add_argument('--domain', type=int, default=None,
                    help='ROS domain id (default: ROS_DOMAIN_ID)')
    return ap


def _wait_for_start_line(event: threading.Event) -> None:
    for line in sys.stdin:
        if line.strip() == 'start':
            event.set()
            return


def run(argv: Optional[Sequence[str]] = None) -> int:
    """Run the ground station (see the module docstring); return the exit code."""
    args = _build_parser().parse_args(argv)
    from std_msgs.msg import String

    from uam_common.ros.qos import LATCHED
    from uam_sim.bringup.mission import MissionClient, MissionError

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    deadline = time.monotonic() + args.timeout

    def alive() -> bool:
        return not stop.is_set() and time.monotonic() < deadline

    client = MissionClient(args.domain, f'ground_{args.role}', alive)
    node = client.node
    node.create_subscription(String, 'controller/mode',
                             lambda m: _say(mode_line(time.monotonic(), m.data)), LATCHED)
    node.create_subscription(String, 'fcu/state',
                             lambda m: _say(fcu_line(time.monotonic(), m.data)), LATCHED)
    code = EXIT_OK
    try:
        if args.role == 'mission':
            go = threading.Event()
            if args.start_on_stdin:
                threading.Thread(target=_wait_for_start_line, args=(go,), daemon=True).start()
            else:
                go.set()
            client.wait_until_ready(mavlink=True, timeout_s=args.ready_timeout)
            _say('ground ready')
            client.wait_for('a "start" line on stdin', go.is_set, args.timeout)
            _say(f'ground started: {client.start(args.ready_timeout) or "ok"}')
            client.wait_for_mode(Mode.DONE, args.mission_timeout)
            _say(f'ground done {time.monotonic():.3f}')
        while alive():
            client.spin(0.1)
    except MissionError as err:
        if not stop.is_set():
            _say(f'ground error {err}')
            code = EXIT_FAILED
    finally:
        client.close()
    return code


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point (``python -m uam_sim.bringup.ground_station``)."""
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
