"""Hybrid visual positioning / impedance controller with its mode machine (DESIGN §7-§8).

``HybridController.step`` takes one control-rate sample (image moments, their rate, the
measured contact force, the disturbance estimate, data ages) and returns the thrust vector
in W with the mode and errors. The node ``hybrid_controller`` and the headless evaluation
both run this class.

Modes: ``IDLE -> POSITIONING -> CONTACT -> SLIDING -> RETREAT -> DONE``, plus ``TEACH``
(records q, commands nothing) and ``HOLD`` (failsafe: positioning on the last good
reference at the stand-off; zero image acceleration while the tag is lost).
"""

from dataclasses import dataclass, field
import math
from typing import Callable, List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from .config import ControllerConfig, MissionConfig
from .dynamics import tool_force_in_v
from .laws import (Errors, ForceFilter, hybrid_accel, image_errors, impedance_accel,
                   ImpedanceFilter, positioning_accel, SELECT_ALL, SELECT_PLANE,
                   thrust_vector)
from .trajectory import Trajectory

IDLE = 'IDLE'
POSITIONING = 'POSITIONING'
CONTACT = 'CONTACT'
SLIDING = 'SLIDING'
RETREAT = 'RETREAT'
DONE = 'DONE'
TEACH = 'TEACH'
HOLD = 'HOLD'
MODES = (IDLE, POSITIONING, CONTACT, SLIDING, RETREAT, DONE, TEACH, HOLD)
COMMANDING = (POSITIONING, CONTACT, SLIDING, RETREAT, DONE, HOLD)


@dataclass
class ControlInput:
    """One control-rate sample.

    Attributes:
        t_s: time of the sample (message stamps, not wall time), s.
        q, q_dot: image moments and rate (V), or None when no valid tag this step.
        f_e_w: measured contact force on the UAM (W), N.
        d_hat_w: disturbance estimate (W), N.
        q_age_s, force_age_s, attitude_age_s: age of the newest sample of each input, s.
    """

    t_s: float
    q: Optional[NDArray]
    q_dot: Optional[NDArray]
    f_e_w: NDArray
    d_hat_w: NDArray
    q_age_s: float = 0.0
    force_age_s: float = 0.0
    attitude_age_s: float = 0.0


@dataclass
class ControlOutput:
    """What one step produced; ``f_w`` is None in modes that command nothing."""

    f_w: Optional[NDArray]
    mode: str
    q_star: NDArray
    e: NDArray
    e_f: NDArray
    accel_v: NDArray
    transition: Optional[Tuple[float, str, str]] = None


@dataclass
class _Timers:
    settle_since: Optional[float] = None
    detect_since: Optional[float] = None
    force_since: Optional[float] = None
    lost_since: Optional[float] = None
    mode_since: float = 0.0
    in_contact: bool = False
    contact_since: Optional[float] = None
    e_f_lp: float = 0.0


@dataclass
class ModeLog:
    """Every transition as ``(t_s, mode, reason)``."""

    entries: List[Tuple[float, str, str]] = field(default_factory=list)


class HybridController:
    """The hybrid law of §7 driven by the mode machine of §8."""

    def __init__(self, config: ControllerConfig, mission: MissionConfig,
                 trajectory: Trajectory,
                 positioning: Callable[..., NDArray] = positioning_accel,
                 feedforward: bool = True) -> None:
        """Create the controller in IDLE.

        Args:
            config, mission: gains and mode-machine settings.
            trajectory: the sliding reference.
            positioning: the positioning law ``(err, q*_ddot, k_c, gamma) -> a`` (the
                comparison methods swap it; default the corrected (26)).
            feedforward: use the reference acceleration ``q*_ddot`` (False for ref23).
        """
        self.config = config
        self.positioning = positioning
        self.feedforward = feedforward
        self.mission = mission
        self.trajectory = trajectory
        self.r_v = config.R_v
        self.lam, self.gam = config.Lambda, config.Gamma
        self.filter = ImpedanceFilter(self.gam, config.M)
        self.force_filter = ForceFilter(config.force_filter_tau_s)
        self.mode = IDLE
        self.log = ModeLog()
        self._t = _Timers()
        self._t_prev: Optional[float] = None
        self._pending: List[Tuple[str, str]] = []
        self._last_q_star = self._approach_reference()
        self.last_good_q: Optional[NDArray] = None
        self._h_lp = 0.0

    # ----- commands (services) -------------------------------------------------------
    def start(self, reason: str = 'start requested') -> Tuple[bool, str]:
        """Request POSITIONING (from IDLE, HOLD or DONE)."""
        if self.mode in (IDLE, HOLD, DONE):
            self._pending.append((POSITIONING, reason))
            return True, f'{self.mode} -> POSITIONING'
        return False, f'cannot start in mode {self.mode}'

    def abort(self, reason: str = 'abort requested') -> Tuple[bool, str]:
        """Request RETREAT from any flying mode."""
        if self.mode in (POSITIONING, CONTACT, SLIDING, HOLD):
            self._pending.append((RETREAT, reason))
            return True, f'{self.mode} -> RETREAT'
        return False, f'nothing to abort in mode {self.mode}'

    def teach(self, on: bool) -> Tuple[bool, str]:
        """Enter TEACH (from IDLE, DONE or HOLD) or leave it to IDLE."""
        if on and self.mode in (IDLE, DONE, HOLD):
            self._pending.append((TEACH, 'teach requested'))
            return True, f'{self.mode} -> TEACH'
        if not on and self.mode == TEACH:
            self._pending.append((IDLE, 'teach finished'))
            return True, 'TEACH -> IDLE'
        return False, f'teach({on}) not allowed in mode {self.mode}'

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Replace the sliding trajectory (takes effect at the next SLIDING entry)."""
        self.trajectory = trajectory

    # ----- references -----------------------------------------------------------------
    def _approach_reference(self) -> NDArray:
        m = self.mission
        return np.array([m.approach_xy_m[0], m.approach_xy_m[1],
                         m.contact_depth_m + m.standoff_m])

    def _reference(self, t_s: float) -> Tuple[NDArray, NDArray, NDArray]:
        m = self.mission
        zero = np.zeros(3)
        if self.mode == POSITIONING:
            return self._approach_reference(), zero, zero
        if self.mode == CONTACT:
            q = self._approach_reference()
            q[2] = m.contact_depth_m
            return q, zero, zero
        if self.mode == SLIDING:
            q, qd, qdd = self.trajectory.sample(t_s - self._t.mode_since)
            return np.asarray(q, dtype=float), np.asarray(qd), np.asarray(qdd)
        if self.mode in (RETREAT, DONE):
            q = self._last_q_star.copy()
            q[2] = m.retreat_depth_m
            return q, zero, zero
        if self.mode == HOLD:
            q = self._last_q_star.copy()
            q[2] = m.contact_depth_m + m.standoff_m
            return q, zero, zero
        return self._last_q_star.copy(), zero, zero

    # ----- the machine ------------------------------------------------------------------
    def _enter(self, t_s: float, mode: str, reason: str) -> Tuple[float, str, str]:
        if self.mode in (POSITIONING, CONTACT, SLIDING):
            self._last_q_star = self._reference(t_s)[0]
        prev = self.mode
        self.mode = mode
        self._t = _Timers(mode_since=t_s, in_contact=self._t.in_contact and mode == SLIDING)
        if mode == CONTACT:
            self.filter.reset()
        entry = (t_s, mode, f'{prev} -> {mode}: {reason}')
        self.log.entries.append(entry)
        return entry

    def _failsafe(self, inp: ControlInput, h: NDArray) -> Optional[Tuple[str, str]]:
        m = self.mission
        if self.mode not in (POSITIONING, CONTACT, SLIDING, RETREAT, DONE, HOLD):
            return None
        if self._h_lp > m.f_abort_n and self.mode != RETREAT:
            return RETREAT, (f'contact force {self._h_lp:.2f} N (low-passed) above f_abort '
                             f'{m.f_abort_n} N')
        if self.mode == HOLD:
            return None
        if inp.attitude_age_s > m.t_stale_s:
            return HOLD, f'attitude data stale ({inp.attitude_age_s:.2f} s)'
        if inp.force_age_s > m.t_stale_s:
            return HOLD, f'force data stale ({inp.force_age_s:.2f} s)'
        if max(map(abs, np.asarray(inp.d_hat_w, dtype=float).tolist())) >= \
                self.config.d_hat_limit_n:
            return HOLD, 'disturbance estimate at its bound'
        if self._t.lost_since is not None and inp.t_s - self._t.lost_since > m.t_lost_s:
            return HOLD, f'tag lost for more than t_lost = {m.t_lost_s} s'
        return None

    def _progress(self, t_s: float, dt: float, err: Errors, e_f: NDArray, h: NDArray,
                  have_q: bool) -> Optional[Tuple[str, str]]:
        m = self.mission
        tm = self._t
        if self.mode in (POSITIONING, HOLD) and have_q:
            if np.linalg.norm(err.e) < m.tol_m:
                tm.settle_since = t_s if tm.settle_since is None else tm.settle_since
                if t_s - tm.settle_since >= m.t_settle_s:
                    return (CONTACT, 'settled at the stand-off') if self.mode == POSITIONING \
                        else (POSITIONING, 'tag back and settled: resuming')
            else:
                tm.settle_since = None
        elif self.mode == CONTACT:
            if not tm.in_contact:
                if h[2] > m.f_detect_n:
                    tm.detect_since = t_s if tm.detect_since is None else tm.detect_since
                    if t_s - tm.detect_since >= m.t_detect_s:
                        tm.in_contact = True
                        tm.contact_since = t_s
                        tm.e_f_lp = float(e_f[2])
                        self.filter.reset()          # sigma resets on contact onset (§7)
                else:
                    tm.detect_since = None
                if not tm.in_contact and t_s - tm.mode_since > m.t_contact_timeout_s:
                    return RETREAT, f'no contact within {m.t_contact_timeout_s} s'
                return None
            # the settle test looks at the low-passed force error, not at its noise, and
            # only once h* has ramped up to its final value
            tm.e_f_lp += (1.0 - math.exp(-dt / m.force_filter_s)) * (float(e_f[2]) - tm.e_f_lp)
            ramped = t_s - tm.contact_since >= m.t_force_ramp_s
            if ramped and abs(tm.e_f_lp) < m.force_tol_n:
                tm.force_since = t_s if tm.force_since is None else tm.force_since
                if t_s - tm.force_since >= m.t_force_settle_s:
                    return SLIDING, f'force settled within {m.force_tol_n} N'
            else:
                tm.force_since = None
        elif self.mode == SLIDING:
            if t_s - tm.mode_since >= self.trajectory.duration_s:
                return RETREAT, 'trajectory finished'
        elif self.mode == RETREAT:
            if t_s - tm.mode_since >= m.retreat_time_s:
                return DONE, 'retreated'
        return None

    def _h_star_now(self, t_s: float) -> NDArray:
        """Return the desired force: reduced while approaching, ramped after contact onset."""
        h_star = self.config.h_star.copy()
        if self.mode != CONTACT:
            return h_star
        m = self.mission
        f_app = min(m.f_approach_n, h_star[2])
        if not self._t.in_contact:
            h_star[2] = f_app
        elif m.t_force_ramp_s > 0.0:
            x = min(1.0, (t_s - self._t.contact_since) / m.t_force_ramp_s)
            h_star[2] = f_app + x * (h_star[2] - f_app)
        return h_star

    def step(self, inp: ControlInput) -> ControlOutput:
        """Run one control step on ``inp`` and return the command."""
        t_s = inp.t_s
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        f_e = self.force_filter.update(dt, inp.f_e_w)
        d_hat = np.asarray(inp.d_hat_w, dtype=float)
        h = tool_force_in_v(self.r_v, f_e)
        if dt > 0.0:
            self._h_lp += (1.0 - math.exp(-dt / self.mission.t_abort_s)) * (h[2] - self._h_lp)
        have_q = inp.q is not None and inp.q_dot is not None
        transition = None
        for mode, reason in self._pending:
            transition = self._enter(t_s, mode, reason)
        self._pending.clear()

        if have_q:
            self.last_good_q = np.asarray(inp.q, dtype=float)
            self._t.lost_since = None
        elif self._t.lost_since is None:
            self._t.lost_since = t_s

        nxt = self._failsafe(inp, h)
        e_f = h - self._h_star_now(t_s)
        q_star, qd_star, qdd_star = self._reference(t_s)
        err = image_errors(inp.q, inp.q_dot, q_star, qd_star) if have_q else \
            Errors(np.zeros(3), np.zeros(3))
        if nxt is None:
            nxt = self._progress(t_s, dt, err, e_f, h, have_q)
        if nxt is not None:
            transition = self._enter(t_s, *nxt)
            e_f = h - self._h_star_now(t_s)
            q_star, qd_star, qdd_star = self._reference(t_s)
            err = image_errors(inp.q, inp.q_dot, q_star, qd_star) if have_q else err

        if self.mode not in COMMANDING:
            return ControlOutput(None, self.mode, q_star, err.e, e_f, np.zeros(3), transition)
        contact_axis = self.mode in (CONTACT, SLIDING)
        sigma = self.filter.update(dt, e_f) if contact_axis else self.filter.sigma
        if not have_q:
            accel = np.zeros(3)   # no image feedback: hold the attitude that cancels d_hat
        else:
            c = self.config
            if not self.feedforward:
                qdd_star = np.zeros(3)
            a_pos = self.positioning(err, qdd_star, c.k_c, c.gamma)
            if contact_axis:
                a_imp = impedance_accel(err, sigma, e_f, qdd_star, c.k_r, self.lam, self.gam, c.M)
                accel = hybrid_accel(a_pos, a_imp, SELECT_PLANE)
            else:
                accel = hybrid_accel(a_pos, a_pos, SELECT_ALL)
        f_w = thrust_vector(accel, self.r_v, self.config.mass_kg, f_e, d_hat)
        return ControlOutput(f_w, self.mode, q_star, err.e, e_f, accel, transition)
