"""The controller's dt follows the frames it really got (issue 20, item 3).

When the detector leaves frames out (the CPU is short, ``frames skipped``), the next
control step's dt is the time between the stamps of the two samples it did get, not a
nominal camera period: the filters integrate over the real gap.
"""

import math

import numpy as np
from uam_control.config import ControllerConfig, MissionConfig
from uam_control.controller import ControlInput, HybridController
from uam_control.trajectory import Hold

F_W = np.array([0.0, 0.0, -3.0])


def _controller() -> HybridController:
    return HybridController(ControllerConfig(), MissionConfig(), Hold((0.0, 0.0, 0.35)))


def _step(ctl: HybridController, t_s: float, f_w: np.ndarray) -> None:
    q = np.array([0.0, 0.0, 0.5])
    ctl.step(ControlInput(t_s=t_s, q=q, q_dot=np.zeros(3), f_e_w=f_w, d_hat_w=np.zeros(3)))


def test_a_step_after_skipped_frames_integrates_over_the_whole_gap():
    every, skipping = _controller(), _controller()
    tau = every.config.force_filter_tau_s
    assert tau > 0.0
    for ctl in (every, skipping):
        _step(ctl, 100.0, np.zeros(3))
    for k in range(1, 5):                      # every frame of a 50 Hz camera
        _step(every, 100.0 + 0.02 * k, F_W)
    _step(skipping, 100.08, F_W)               # frames 1-3 skipped: one step over 80 ms
    expected = F_W * (1.0 - math.exp(-0.08 / tau))
    np.testing.assert_allclose(every.force_filter.y, expected, atol=1e-12)
    np.testing.assert_allclose(skipping.force_filter.y, expected, atol=1e-12)
    one_period = F_W * (1.0 - math.exp(-0.02 / tau))   # what a nominal 20 ms dt would give
    assert abs(skipping.force_filter.y[2] - one_period[2]) > 0.1 * abs(expected[2])
