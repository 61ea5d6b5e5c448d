"""Simulator, headless evaluation, graph runner and flight-bag tools for the UAM."""
