"""Fiducial tag detection, virtual-camera image moments and their rate estimate."""
