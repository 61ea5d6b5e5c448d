"""Shared pytest fixtures for the whole suite.

Fixtures:
- ``repo_root``: the repository root (a ``pathlib.Path``).
- ``venv_bin``: the folder holding the running interpreter, where the console scripts of the
  editable-installed packages (``uam-bag``, ``sim``, ...) and ``colcon``/``flake8`` live.
- ``ros_domain_id``: a random, probably unused ROS domain id in [100, 200]; also exported as
  ``ROS_DOMAIN_ID`` for the duration of the test, so subprocesses started by the test inherit it.
- ``rclpy_context``: a private, initialised ``rclpy.Context`` on that domain, shut down after the
  test. Pass it to nodes as ``context=`` and to ``SingleThreadedExecutor(context=...)``.
- ``free_udp_port``: a callable returning a UDP port on 127.0.0.1 that was free a moment ago.
"""

import pathlib
import random
import socket
import sys
from typing import Callable, Iterator

import pytest
from uam_common.ros import dds_profile

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent

# Every participant of the suite (the tests' probes and the processes they start, which
# inherit it) with the project's Fast DDS profile, as the project's own processes run: a
# probe joining a running graph must not stall it (uam_common.ros.dds_profile).
dds_profile.prepare()

DOMAIN_ID_RANGE = (100, 200)
# Fast DDS (RTPS spec defaults): port base 7400, domain gain 250, participant 0's metatraffic
# unicast port at offset 10. If that port is taken, some participant already lives in the domain.
_RTPS_PORT_BASE = 7400
_RTPS_DOMAIN_GAIN = 250
_RTPS_UNICAST_OFFSET = 10
# Not seeded on purpose: several test sessions share the machine and must not pick the same id.
_SYSTEM_RNG = random.SystemRandom()


def _udp_port_is_free(port: int, host: str = '0.0.0.0') -> bool:
    """Return True when a UDP socket can be bound to ``(host, port)`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def pick_ros_domain_id(attempts: int = 20) -> int:
    """Return a random domain id in DOMAIN_ID_RANGE whose first participant port is unused.

    This is a heuristic ("free-ish"): it only proves that no participant 0 of that domain runs on
    this host at this instant. After ``attempts`` taken ids it returns the last one drawn.
    """
    low, high = DOMAIN_ID_RANGE
    domain_id = _SYSTEM_RNG.randint(low, high)
    for _ in range(attempts):
        port = _RTPS_PORT_BASE + _RTPS_DOMAIN_GAIN * domain_id + _RTPS_UNICAST_OFFSET
        if _udp_port_is_free(port):
            return domain_id
        domain_id = _SYSTEM_RNG.randint(low, high)
    return domain_id


@pytest.fixture(scope='session')
def repo_root() -> pathlib.Path:
    """Return the repository root folder."""
    return REPO_ROOT


@pytest.fixture(scope='session')
def venv_bin() -> pathlib.Path:
    """Return the folder of the running interpreter (the venv's ``bin``)."""
    return pathlib.Path(sys.executable).parent


@pytest.fixture
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """Return a free-ish ROS domain id and export it as ROS_DOMAIN_ID for this test."""
    domain_id = pick_ros_domain_id()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    return domain_id


@pytest.fixture
def rclpy_context(ros_domain_id: int) -> Iterator['rclpy.context.Context']:  # noqa: F821
    """Yield a private rclpy Context initialised on ``ros_domain_id``; shut it down afterwards.

    No signal handlers are installed, so Ctrl-C still reaches pytest. Destroy your nodes (and
    executors) before the test returns.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def free_udp_port() -> Callable[[], int]:
    """Return a callable giving a UDP port on 127.0.0.1 that is free at the time of the call."""
    from uam_sim.bringup.processes import free_udp_port as free_port
    return free_port
