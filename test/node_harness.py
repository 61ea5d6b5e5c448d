"""Bounded spins and the in-process node harness of the node tests."""

import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from uam_common.ros.qos import RELIABLE


def spin_until(executor, cond, timeout_s: float, step_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``cond()`` holds or ``timeout_s`` passes; return ``cond()``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        executor.spin_once(timeout_sec=step_s)
    return cond()


def spin_for(executor, duration_s: float, step_s: float = 0.005) -> None:
    """Spin ``executor`` for ``duration_s``."""
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=step_s)


class NodeHarness:
    """The node under test and a ``tester`` node in one executor, spun in bounded loops.

    ``collect(topic, type)`` gathers a topic's messages in ``got[topic]``; the test files
    add their publishers and their own ``wait_matched``.
    """

    def __init__(self, context, node):
        self.node = node
        self.tester = Node('tester', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self.executor.add_node(self.tester)
        self.got = {}
        self.pubs = {}

    def collect(self, topic, msg_type, qos=RELIABLE):
        self.got[topic] = []
        self.tester.create_subscription(msg_type, topic, self.got[topic].append, qos)

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_until(self, cond, timeout_s: float = 3.0) -> bool:
        return spin_until(self.executor, cond, timeout_s)

    def spin_for(self, duration_s: float) -> None:
        spin_for(self.executor, duration_s)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.tester.destroy_node()
