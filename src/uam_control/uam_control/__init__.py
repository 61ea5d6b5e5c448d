"""Sliding-mode disturbance observer and hybrid visual positioning / impedance controller."""
