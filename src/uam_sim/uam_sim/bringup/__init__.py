"""Bringing the graph up: scenario -> node parameters, the supervisor, faults, MissionClient.

``from uam_sim.bringup import MissionClient`` loads ``uam_sim.bringup.mission`` (rclpy) on
first use only, so the pure modules of this package still import without ROS.
"""

from typing import Any

__all__ = ['MissionClient', 'MissionError']


def __getattr__(name: str) -> Any:
    if name in __all__:
        from uam_sim.bringup import mission
        return getattr(mission, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
