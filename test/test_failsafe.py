"""Failsafe paths of the controller core in closed loop (docs/safety.md), on simulated time.

Each case flies paper_sim headless (ideal features: the same cores as the nodes, no
rendering) with a perception stall injected by ``RunOptions.blackout``, or drives the core
directly; nothing here depends on the wall clock. The flights have the scenarios' realism
on (uam_sim.world.realism: the vehicle is not its model); where a bound is the mode
machine's own (exact only when the model is), the case flies ``ideal_plant`` too.
"""

import dataclasses

import numpy as np
from plant11 import Plant11
import pytest
from uam_common.errors import ConfigError
from uam_common.geometry import GRAVITY_MPS2
from uam_control.config import ControllerConfig, MissionConfig
from uam_control.controller import (CONTACT, ControlInput, DONE, HANDOVER, HOLD, HybridController,
                                    POSITIONING, RETREAT, SLIDING)
from uam_control.laws import positioning_accel_printed
from uam_control.observer import DisturbanceObserver, ObserverConfig
from uam_control.trajectory import Hold
from uam_sim.eval.runner import run_closed_loop, RunError, RunOptions
from uam_sim.world.scenario import load_scenario
from uam_sim.world.scenario_control import mission_config

H_STAR = 5.0          # paper_sim's h*_z, N
DT = 0.02
FLIGHT = [POSITIONING, CONTACT, SLIDING, RETREAT, DONE]


def _fly(blackout=None, seed=0, duration_s=40.0, scenario='paper_sim', ideal_plant=False):
    log = run_closed_loop(load_scenario(scenario), RunOptions(
        seed=seed, ideal_features=True, blackout=blackout, duration_s=duration_s,
        ideal_plant=ideal_plant))
    return log, log.arrays()


def _last_image_before(a, t_s):
    """Return the time the last image before ``t_s`` reached the controller."""
    seen = np.isfinite(a['corners_px'][:, 0, 0]) & (a['t_s'] <= t_s)
    return float(a['t_s'][np.flatnonzero(seen)[-1]])


def _fault_index(a, mode, offset_s):
    return int(np.argmax(a['mode'] == mode)) + int(round(offset_s / DT))


def _entered(log, mode):
    return [t for t, m, _ in log.transitions if m == mode]


@pytest.mark.parametrize('mode, offset_s', [(POSITIONING, 1.0), (CONTACT, 1.5),
                                            (SLIDING, 1.0)])
def test_blind_hold_is_bounded_then_hands_over(mode, offset_s):
    log, a = _fly(blackout=(mode, offset_s, 3.0))
    i = _fault_index(a, mode, offset_s)
    t_fault = a['t_s'][i]
    handover = _entered(log, HANDOVER)
    assert len(handover) == 1
    # never commanding without an image for longer than t_hold_max (1 s) after the last
    # image reached the controller (about one camera period after t_fault: the frame delay)
    t_last = _last_image_before(a, handover[0])
    assert t_fault <= t_last <= t_fault + 2 * DT + 1e-9
    assert handover[0] - t_last <= MissionConfig().t_hold_max_s + 1e-9
    reasons = [r for _, m, r in log.transitions if m == HANDOVER]
    assert 'no image' in reasons[0]
    # it stays handed over (only start() resumes) and the autopilot's hold keeps it close
    assert (a['mode'][a['t_s'] >= handover[0]] == HANDOVER).all()
    span = slice(i, i + int(10.0 / DT))
    dist = np.linalg.norm(a['p_cam_w'][span] - a['p_cam_w'][i], axis=1)
    assert dist.max() < 0.5
    assert a['h_true'][i:, 2].max() <= 2.0 * H_STAR


def test_blind_hold_brakes_then_levels_at_the_thrust_that_last_held():
    log, a = _fly(blackout=(POSITIONING, 1.0, 3.0))
    hold = np.flatnonzero(a['mode'] == HOLD)
    assert len(hold)
    f = a['f_cmd_w'][hold]
    # sideways only the braking of the last image rate, decaying (no stale d_hat)
    k = MissionConfig().blind_brake_1ps
    q_dot_last = np.abs(a['q_dot_est'][hold[0] - 30]).max()
    assert np.abs(f[:, :2]).max() <= 1.5 * k * q_dot_last + 1e-9
    assert np.abs(f[-3:, :2]).max() < 0.5 * np.abs(f[:3, :2]).max() + 1e-6
    # the thrust that held: the real weight in the model's newtons (the bridge's curve is
    # quadratic as the plant's, which makes (1 + hover_thrust_error) of what it is told)
    scn = load_scenario('paper_sim')
    r = scn.realism
    weight_model_n = 1.5 * (1 + r.mass_error) * GRAVITY_MPS2 / (1 + r.hover_thrust_error)
    assert abs(np.median(f[:, 2]) - weight_model_n) < 0.8


def test_a_blind_hold_right_after_the_start_hovers_on_the_autopilots_hover():
    """Before the start the thrust that holds is the hold's, as the estimate shows it."""
    ctl = HybridController(ControllerConfig(), MissionConfig(), Hold((-0.1, 0.0, 0.35)))
    q = np.array([-0.1, 0.0, 0.5])
    t_hover = 1.12 * 1.5 * GRAVITY_MPS2                # the vehicle needs 12 % more than m g
    d0 = np.array([0.0, 0.0, 1.5 * GRAVITY_MPS2 - t_hover])
    for k in range(5):                                 # IDLE: nobody commands
        out = ctl.step(ControlInput(k * DT, q, np.zeros(3), np.zeros(3), d0))
        assert out.f_w is None
    assert ctl.start()[0]
    out = ctl.step(ControlInput(5 * DT, q, np.zeros(3), np.zeros(3), d0))
    assert out.mode == POSITIONING
    assert out.f_w[2] == pytest.approx(t_hover, abs=0.3)       # bumpless from the hold
    out = ctl.step(ControlInput(6 * DT, None, None, np.zeros(3), d0))  # the tag gone at once
    for k in range(7, 7 + int(0.6 / DT)):
        out = ctl.step(ControlInput(k * DT, None, None, np.zeros(3), d0))
    assert out.mode == HOLD and out.blind
    assert out.f_w[2] == pytest.approx(t_hover, abs=0.3)       # not m g = 14.7 N


def test_tag_lost_while_sliding_backs_off_and_never_presses_harder():
    log, a = _fly(blackout=(SLIDING, 1.0, 2.0))
    i = _fault_index(a, SLIDING, 1.0)
    assert _entered(log, HOLD) and 'tag lost' in log.transitions[3][2]
    h = a['h_true'][:, 2]
    assert h[i:].max() <= 1.5 * H_STAR             # the 32 N of the old HOLD: gone
    # off the blade within 0.6 s of the loss, and moved away along the normal (+q_z)
    off = i + int(0.6 / DT)
    assert h[off:off + int(1.0 / DT)].max() == 0.0
    q_z = a['q_true'][:, 2]
    # the open-loop back-off (6 cm planned) moves at least 2 cm before the hand-over: with
    # the plant's model error the thrust that held is 0.24 N short once the contact is gone
    assert q_z[i + int(1.2 / DT)] - q_z[i] > 0.02
    # the back-off speed is bounded (open loop, plus the release of the contact spring)
    v = np.diff(q_z[i:i + int(1.5 / DT)]) / DT
    assert v.max() < 2.0 * MissionConfig().backoff_speed_mps


def test_short_stall_in_sliding_resumes_the_mission():
    # 50 s: the resumed mission repeats the approach and the whole slide
    log, a = _fly(blackout=(SLIDING, 1.0, 0.5), duration_s=50.0)
    modes = [m for _, m, _ in log.transitions]
    assert modes[:4] == [POSITIONING, CONTACT, SLIDING, HOLD]
    assert modes[4:] == [POSITIONING, CONTACT, SLIDING, RETREAT, DONE]
    assert a['h_true'][:, 2].max() <= 1.5 * H_STAR


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_contact_onset_stays_under_one_and_a_half_h_star(seed):
    log, a = _fly(seed=seed)
    assert [m for _, m, _ in log.transitions] == FLIGHT
    contact = a['mode'] == CONTACT
    assert a['h_true'][contact, 2].max() <= 1.5 * H_STAR
    assert a['h_true'][:, 2].max() <= 2.0 * H_STAR


@pytest.mark.parametrize('ideal_plant, disturbance, bound', [
    (True, 'none', 1.5), (False, 'none', 1.5), (False, None, 4.0)])
def test_contact_onset_on_the_board_of_task_a(ideal_plant, disturbance, bound):
    # the touch at 6 mm/s stays under 1.5 h* with and without the model error; Table IV's
    # disturbance (N(0, 0.1) on every axis, band-limited) is 0.2 h* on the contact axis and
    # swings the onset to 0.95-1.65 N on seeds 0-2 (1.9-3.3 h*)
    log = run_closed_loop(load_scenario('paper_experiment_a'), RunOptions(
        seed=0, ideal_features=True, duration_s=45.0, ideal_plant=ideal_plant,
        disturbance=disturbance))
    a = log.arrays()
    assert [m for _, m, _ in log.transitions] == FLIGHT
    assert a['h_true'][a['mode'] == CONTACT, 2].max() <= bound * 0.5


def test_abort_threshold_defaults_to_twice_h_star():
    scn = load_scenario('paper_sim')
    ctl = HybridController(ControllerConfig(), mission_config(scn), Hold((0.0, 0.0, 0.35)))
    assert ctl.f_abort_n == pytest.approx(2.0 * H_STAR)
    ctl2 = HybridController(ControllerConfig(), MissionConfig(f_abort_n=7.0),
                            Hold((0.0, 0.0, 0.35)))
    assert ctl2.f_abort_n == 7.0


def _core(mission=None, positioning=None):
    kwargs = {} if positioning is None else {'positioning': positioning}
    ctl = HybridController(ControllerConfig(), mission or MissionConfig(),
                           Hold((-0.1, 0.0, 0.35)), **kwargs)
    ctl.start()
    return ctl


def test_stale_force_in_contact_backs_off_at_the_bounded_speed():
    ctl = _core()
    q = np.array([-0.1, 0.0, 0.35])
    ctl._pending.clear()
    ctl.mode = SLIDING                          # as if in contact (the core's own state)
    ctl._t.mode_since = 0.0
    ctl._t_last_q = 0.0
    out = ctl.step(ControlInput(0.0, q, np.zeros(3), np.zeros(3), np.zeros(3),
                                force_age_s=1.0))
    assert out.mode == HOLD and 'force data stale' in ctl.log.entries[-1][2]
    z = []
    for k in range(1, 60):
        out = ctl.step(ControlInput(k * DT, q, np.zeros(3), np.zeros(3), np.zeros(3),
                                    force_age_s=1.0))
        z.append(out.q_star[2])
    rate = np.diff(z) / DT
    assert rate.max() <= MissionConfig().backoff_speed_mps + 1e-9
    assert z[-1] > 0.35 + 0.1                  # moving away toward the stand-off
    assert ctl.mode == HOLD                    # no resume while the force is stale


def test_a_stalled_controller_backs_off_when_it_runs_again_in_contact():
    ctl = _core()
    q = np.array([-0.1, 0.0, 0.35])
    ctl._pending.clear()
    ctl.mode = SLIDING
    ctl._t.mode_since = 0.0
    ctl.step(ControlInput(0.0, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    ctl.step(ControlInput(DT, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert ctl.mode == SLIDING
    ctl.step(ControlInput(DT + 0.5, q, np.zeros(3), np.zeros(3), np.zeros(3)))   # SIGSTOP
    assert ctl.mode == HOLD and 'no control step' in ctl.log.entries[-1][2]


def test_a_hold_that_cannot_resume_hands_over():
    ctl = _core()
    off = np.array([-0.1, 0.05, 0.5])              # 5 cm off the stand-off: never settles
    ctl.step(ControlInput(0.0, off, np.zeros(3), np.zeros(3), np.zeros(3), force_age_s=1.0))
    assert ctl.mode == HOLD
    k = 1
    while ctl.mode == HOLD and k < 1000:
        ctl.step(ControlInput(k * DT, off, np.zeros(3), np.zeros(3), np.zeros(3)))
        k += 1
    assert ctl.mode == HANDOVER and 'could not resume' in ctl.log.entries[-1][2]
    assert k * DT == pytest.approx(MissionConfig().t_hold_resume_s, abs=3 * DT)


def test_handover_resumes_only_on_start_or_auto_resume():
    ctl = _core()
    q = np.array([-0.1, 0.0, 0.5])
    for k in range(80):                         # never an image: hand-over after 1 s
        out = ctl.step(ControlInput(k * DT, None, None, np.zeros(3), np.zeros(3)))
    assert ctl.mode == HANDOVER and out.f_w is None
    for k in range(80, 400):                    # the tag is back: still handed over
        out = ctl.step(ControlInput(k * DT, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert ctl.mode == HANDOVER and out.f_w is None
    assert ctl.start()[0]
    ctl.step(ControlInput(400 * DT, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert ctl.mode == POSITIONING

    auto = _core(dataclasses.replace(MissionConfig(), auto_resume=True))
    for k in range(80):
        auto.step(ControlInput(k * DT, None, None, np.zeros(3), np.zeros(3)))
    assert auto.mode == HANDOVER
    moving = np.array([0.0, 0.2, 0.0])          # tracked but moving: not settled
    for k in range(80, 250):
        auto.step(ControlInput(k * DT, q, moving, np.zeros(3), np.zeros(3)))
    assert auto.mode == HANDOVER
    for k in range(250, 400):
        auto.step(ControlInput(k * DT, q, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert auto.mode == POSITIONING
    assert 'auto_resume' in auto.log.entries[-1][2]


def test_envelope_catches_a_diverging_law_before_it_flies_away():
    """The paper's printed (26) diverges; the envelope hands over before it is 0.4 m off."""
    ctl = _core(positioning=positioning_accel_printed)
    plant = Plant11(ctl.R_v, 1.5, np.array([-0.05, 0.02, 0.5]))
    q_star = np.array([-0.1, 0.0, 0.5])
    for k in range(500):
        out = ctl.step(ControlInput(k * DT, plant.q.copy(), plant.q_dot.copy(), np.zeros(3),
                                    np.zeros(3)))
        if out.f_w is None:
            break
        plant.advance(DT, out.f_w, np.zeros(3))
    assert ctl.mode == HANDOVER
    assert 'safety envelope' in ctl.log.entries[-1][2]
    assert np.linalg.norm(plant.q - q_star) < 0.4


def test_observer_does_not_integrate_an_image_gap():
    obs = DisturbanceObserver(ObserverConfig(mass_kg=1.5, r_v=ControllerConfig().r_v))
    q, qd = np.array([0.0, 0.0, 0.5]), np.zeros(3)
    f = np.array([0.3, -0.2, 1.5 * GRAVITY_MPS2])
    for _ in range(200):
        obs.update(DT, q, qd, f, np.zeros(3))
    frozen = obs.d_hat
    assert np.abs(frozen).max() > 0.05
    # 2 s without an image, then a sample far from the last: no integration of the gap
    after = obs.update(2.0, q + 0.3, qd + 0.5, f, np.zeros(3))
    np.testing.assert_allclose(after, frozen, atol=1e-3)   # d_o: d_hat less its s_tilde term
    assert obs.gaps == 1
    assert np.abs(after).max() <= obs.config.d_limit_n


@pytest.mark.parametrize('kwargs, field', [
    ({'t_hold_max_s': 0.4}, 't_hold_max_s'),
    ({'t_lost_contact_s': 0.9}, 't_lost_contact_s'),
    ({'touch_speed_mps': 0.5}, 'touch_speed_mps'),
    ({'f_abort_n': 0.5}, 'f_abort_n'),
    ({'backoff_speed_mps': 0.0}, 'backoff_speed_mps'),
    ({'env_thrust_frac': 1.5}, 'env_thrust_frac'),
])
def test_failsafe_settings_are_validated(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        MissionConfig(**kwargs)


def test_blackout_option_is_validated():
    with pytest.raises(RunError, match='blackout'):
        RunOptions(blackout=('FLYING', 1.0, 2.0))
    with pytest.raises(RunError, match='blackout'):
        RunOptions(blackout=(SLIDING, 1.0, 0.0))


def test_done_keeps_commanding_with_the_tag():
    log, a = _fly()
    assert _entered(log, DONE)
    assert np.isfinite(a['f_cmd_w'][a['mode'] == DONE]).all()
