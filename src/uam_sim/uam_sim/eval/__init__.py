"""Evaluation: headless runner, metrics, plots, bag evaluation, teach runs, their CLIs, demo."""
