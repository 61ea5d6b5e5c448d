"""Bringing the graph up: scenario -> node parameters, the supervisor, faults, MissionClient."""
