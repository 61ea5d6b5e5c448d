"""``run_node``, the main of every node: its executor choice and its shutdown on signals."""

import os
import signal
import subprocess
import time

import pytest
from rclpy.executors import SingleThreadedExecutor

from uam_common.errors import NodeConfigError
from uam_common.ros.node import EXECUTOR_ENV, make_executor


def test_make_executor_choices(rclpy_context, monkeypatch):
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    events = make_executor(context=rclpy_context)
    assert not isinstance(events, SingleThreadedExecutor)
    assert type(events).__name__ == 'EventsExecutor'
    events.shutdown()
    monkeypatch.setenv(EXECUTOR_ENV, ' Single ')
    single = make_executor(context=rclpy_context)
    assert isinstance(single, SingleThreadedExecutor)
    single.shutdown()
    with pytest.raises(NodeConfigError, match=EXECUTOR_ENV):
        make_executor('multi')


def test_unknown_executor_refuses_to_start(venv_bin, ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), **{EXECUTOR_ENV: 'fast'})
    proc = subprocess.run([str(venv_bin / 'disturbance_observer')], env=env,
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert 'bad configuration' in proc.stderr and EXECUTOR_ENV in proc.stderr


def _run_until_ticking(exe, env):
    """Start ``exe`` and wait for its start-up line; return the process."""
    proc = subprocess.Popen([str(exe)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    assert 'sim:' in line, line
    time.sleep(1.0)                  # its 200 Hz timer publishes all the while
    return proc


@pytest.mark.parametrize('executor', ['events', 'single'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_a_busy_node_cleanly(venv_bin, ros_domain_id, executor, sig):
    """A signal ends the sim, which ticks and publishes at 200 Hz, with exit code 0.

    The summary line is printed and no callback runs on a context already shut down (the
    traceback and FATAL line seen before run_node handled the signals itself).
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), **{EXECUTOR_ENV: executor})
    proc = _run_until_ticking(venv_bin / 'sim', env)
    try:
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=5.0)
    assert proc.returncode == 0, out
    assert 'frames published' in out
    for bad in ('Traceback', 'FATAL', 'Exception', 'context is invalid'):
        assert bad not in out, out


@pytest.mark.parametrize('cli', [['uam-graph', '--isolated', '--duration', '5'],
                                 ['uam-bag', 'record', '--all', '-o', 'bag']])
def test_unknown_executor_is_an_ordinary_mistake_for_the_tools(venv_bin, cli, tmp_path):
    """uam-graph and uam-bag refuse a bad UAM_EXECUTOR up front (exit 2, nothing started)."""
    env = dict(os.environ, **{EXECUTOR_ENV: 'fast'})
    proc = subprocess.run([str(venv_bin / cli[0])] + cli[1:], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert EXECUTOR_ENV in proc.stdout + proc.stderr
    assert 'started' not in proc.stdout + proc.stderr
    assert not (tmp_path / 'bag').exists()
