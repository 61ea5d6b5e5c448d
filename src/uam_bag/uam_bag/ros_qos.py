"""Conversions between rclpy QoS profiles and the ``rosbags`` QoS records stored in bags.

Also the two QoS decisions of the bag tools, made as ``ros2 bag`` makes them:
- ``subscription_qos(offered)``: what the recorder subscribes with, so that it matches every
  publisher: reliable only if all publishers are reliable, transient local only if all are
  (then a latched message sent before the recorder started is still recorded);
- ``publisher_qos(stored)``: what the player publishes with: the recorded publishers'
  reliability and durability (a latched topic is latched again), keep-last history with the
  recorded depth, or 1 (latched) / 10 (other) when discovery did not report a depth.
"""

import importlib
from typing import Sequence

from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)

RECORD_DEPTH = 100


def _time(d: Duration) -> QosTime:
    sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def _duration(t: QosTime) -> Duration:
    return Duration(nanoseconds=int(t.sec) * 1_000_000_000 + int(t.nsec))


def _enum(target, value, default):
    try:
        return target(int(value))
    except ValueError:
        return default


def to_bag_qos(profile: QoSProfile) -> Qos:
    """Return an rclpy ``QoSProfile`` (e.g. from ``get_publishers_info_by_topic``) for a bag."""
    return Qos(
        history=_enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=_enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=_enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=_enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """Return the recorder's subscription profile that matches every offered profile."""
    reliable = bool(offered) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def publisher_qos(stored: Sequence[Qos]) -> QoSProfile:
    """Return the player's publisher profile for a topic recorded with ``stored`` profiles."""
    reliable = any(q.reliability == QosReliability.RELIABLE for q in stored) or not stored
    latched = any(q.durability == QosDurability.TRANSIENT_LOCAL for q in stored)
    depths = [q.depth for q in stored if q.history == QosHistory.KEEP_LAST and q.depth > 0]
    depth = max(depths) if depths else (1 if latched else 10)
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
    if stored:
        first = stored[0]
        profile.deadline = _duration(first.deadline)
        profile.lifespan = _duration(first.lifespan)
        liveliness = _enum(LivelinessPolicy, first.liveliness.value,
                           LivelinessPolicy.SYSTEM_DEFAULT)
        if liveliness != LivelinessPolicy.UNKNOWN:
            profile.liveliness = liveliness
        profile.liveliness_lease_duration = _duration(first.liveliness_lease_duration)
    return profile


def message_class(msgtype: str):
    """Return the Python class of ``'pkg/msg/Type'``; raise ``ValueError`` if not importable."""
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type {msgtype!r} is not of the form pkg/msg/Type')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f'message type {msgtype!r} is not installed') from None
