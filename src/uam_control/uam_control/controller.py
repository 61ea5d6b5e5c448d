"""Hybrid visual positioning / impedance controller with its mode machine (DESIGN §7-§8).

``HybridController.step`` takes one control-rate sample (image moments, their rate, the
measured contact force, the disturbance estimate, data ages) and returns the thrust vector
in W with the mode and errors. The node ``hybrid_controller`` and the headless evaluation
both run this class.

Modes: ``IDLE -> POSITIONING -> CONTACT -> SLIDING -> RETREAT -> DONE``, plus ``TEACH``
(records q, commands nothing), ``HOLD`` and ``HANDOVER`` (failsafes, docs/safety.md):

- HOLD with the tag in view: positioning to the stand-off on the last good reference, the
  reference moving away from the surface at ``backoff_speed_mps`` at most; it resumes
  POSITIONING once the inputs are fresh and the pose has settled, or hands over after
  ``t_hold_resume_s``.
- HOLD without the tag ("blind"): level hover at the thrust that last held (no lateral
  force, no stale ``d_hat``), with an open-loop back-off along the surface normal when the
  tag was lost in or near contact. Blind commanding lasts at most ``t_hold_max_s`` after
  the last image, counted in every mode.
- HANDOVER: the controller commands nothing; the bridge hands the vehicle to the
  autopilot's own position hold. Only ``start()`` (or ``auto_resume``) leaves it.

CONTACT approaches the contact depth on a speed-limited reference (``approach_speed_mps``,
then ``touch_speed_mps`` within ``slow_zone_m``) that stops where the tool first touches,
so the contact onset stays under 1.5 h*. A safety envelope (tilt, thrust, commanded
acceleration and its rate, |e_dot|, growth of |e|) is checked in every mode that commands with the
image; leaving it gives RETREAT from CONTACT / SLIDING and HANDOVER otherwise.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.dynamics import tool_force_in_v
from uam_common.errors import ConfigError
from uam_common.geometry import E3, GRAVITY_MPS2

from .config import ControllerConfig, MissionConfig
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
HANDOVER = 'HANDOVER'
MODES = (IDLE, POSITIONING, CONTACT, SLIDING, RETREAT, DONE, TEACH, HOLD, HANDOVER)
COMMANDING = (POSITIONING, CONTACT, SLIDING, RETREAT, DONE, HOLD)
HOVER_FILTER_S = 1.0      # low-pass of the thrust that holds (f_z + f_e,z) for blind HOLD
APPROACH_LEAD_S = 0.3     # the approach reference leads the vehicle by at most this much of
APPROACH_LEAD_MIN_M = 0.003   # its speed (at least 3 mm: the image noise on q_z)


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
    """What one step produced; ``f_w`` is None in modes that command nothing.

    ``blind`` is True when the command was made without image feedback (level hover or
    back-off in HOLD, or the short wait before HOLD).
    """

    f_w: Optional[NDArray]
    mode: str
    q_star: NDArray
    e: NDArray
    e_f: NDArray
    accel_v: NDArray
    transition: Optional[Tuple[float, str, str]] = None
    blind: bool = False
    q_star_dot: Optional[NDArray] = None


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
    touched: bool = False             # CONTACT: the tool touched, the approach stopped
    e_entry: Optional[float] = None   # |e| at the mode's first image step (envelope)
    track_since: Optional[float] = None   # HANDOVER: tag tracked and still since


class _Ramp:
    """A reference moving in a straight line from ``start`` to ``target`` at ``speed``."""

    def __init__(self, t0_s: float, start: NDArray, target: NDArray, speed: float) -> None:
        self.t0_s = t0_s
        self.start = np.asarray(start, dtype=float).copy()
        self.target = np.asarray(target, dtype=float).copy()
        delta = self.target - self.start
        dist = float(np.linalg.norm(delta))
        self.duration_s = dist / speed
        self.velocity = delta * (speed / dist) if dist > 0.0 else np.zeros(3)

    def sample(self, t_s: float) -> Tuple[NDArray, NDArray]:
        """Return ``(q*, q*_dot)`` at ``t_s``."""
        tau = t_s - self.t0_s
        if tau >= self.duration_s:
            return self.target.copy(), np.zeros(3)
        return self.start + self.velocity * max(0.0, tau), self.velocity.copy()

    def done(self, t_s: float) -> bool:
        """Return True once the reference has reached its target."""
        return t_s - self.t0_s >= self.duration_s


def approach_depth(t_s: float, z0_m: float, contact_depth_m: float, m: MissionConfig
                   ) -> Tuple[float, float]:
    """Return ``(q*_z, q*_z_dot)`` of the CONTACT approach ``t_s`` after it started at ``z0_m``.

    The reference moves toward the surface at ``approach_speed_mps`` down to
    ``contact_depth + slow_zone_m``, then at ``touch_speed_mps`` down to
    ``contact_depth - approach_overshoot_m``, where it stops.
    """
    z_slow = contact_depth_m + m.slow_zone_m
    z_end = contact_depth_m - m.approach_overshoot_m
    fast = max(0.0, z0_m - max(z_slow, z_end))
    t_fast = fast / m.approach_speed_mps
    if t_s < t_fast:
        return z0_m - m.approach_speed_mps * t_s, -m.approach_speed_mps
    z1 = z0_m - fast
    z = z1 - m.touch_speed_mps * (t_s - t_fast)
    if z <= z_end:
        return min(z1, z_end), 0.0
    return z, -m.touch_speed_mps


def backoff_accel(tau_s: float, m: MissionConfig) -> float:
    """Return the blind back-off's acceleration away from the surface at ``tau_s``, m/s^2.

    A trapezoidal speed profile: ``backoff_accel_mps2`` up to ``backoff_speed_mps``, a
    coast, the same deceleration to rest after ``backoff_distance_m`` (a triangle when the
    distance is too short for the full speed).
    """
    a, v, d = m.backoff_accel_mps2, m.backoff_speed_mps, m.backoff_distance_m
    t_acc = v / a
    if a * t_acc * t_acc > d:                 # triangle: never reaches v
        t_acc = math.sqrt(d / a)
        t_coast = 0.0
    else:
        t_coast = (d - a * t_acc * t_acc) / v
    if tau_s < 0.0:
        return 0.0
    if tau_s < t_acc:
        return a
    if tau_s < t_acc + t_coast:
        return 0.0
    if tau_s < 2.0 * t_acc + t_coast:
        return -a
    return 0.0


@dataclass
class ModeLog:
    """Every transition as ``(t_s, mode, reason)``."""

    entries: List[Tuple[float, str, str]] = field(default_factory=list)


def sliding_reference(trajectory: Trajectory, t_s: float, ramp_s: float
                      ) -> Tuple[NDArray, NDArray, NDArray]:
    """Return ``(q*, q*_dot, q*_ddot)`` ``t_s`` after SLIDING entry, with a smooth start.

    With ``ramp_s > 0`` the trajectory runs on a warped time ``tau(t)`` whose rate
    ``r = 3 x^2 - 2 x^3`` (``x = t / ramp_s``) rises from 0 to 1 over ``ramp_s``:
    ``q* = traj(tau)``, ``q*_dot = traj'(tau) r``,
    ``q*_ddot = traj''(tau) r^2 + traj'(tau) r_dot``.
    The reference leaves the contact point at rest; from ``ramp_s`` on it is the trajectory
    ``ramp_s / 2`` late.
    """
    if ramp_s <= 0.0 or t_s >= ramp_s:
        q, qd, qdd = trajectory.sample(t_s - 0.5 * ramp_s if ramp_s > 0.0 else t_s)
        return np.asarray(q, dtype=float), np.asarray(qd, dtype=float), \
            np.asarray(qdd, dtype=float)
    x = max(0.0, t_s) / ramp_s
    tau = ramp_s * (x ** 3 - 0.5 * x ** 4)
    r = 3.0 * x * x - 2.0 * x ** 3
    r_dot = (6.0 * x - 6.0 * x * x) / ramp_s
    q, qd, qdd = trajectory.sample(tau)
    qd = np.asarray(qd, dtype=float)
    return (np.asarray(q, dtype=float), qd * r, np.asarray(qdd, dtype=float) * r * r
            + qd * r_dot)


class HybridController:
    """The hybrid law of §7 driven by the mode machine and failsafes of §8."""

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
        self._last_q_dot = np.zeros(3)
        self._t_last_q: Optional[float] = None
        self._commanding_since = -math.inf
        self._h_lp = 0.0
        self.f_hover_n = config.mass_kg * GRAVITY_MPS2   # the thrust that last held, N
        self._ramp: Optional[_Ramp] = None
        self._approach_z0 = 0.0
        self._touch_z: Optional[float] = None
        self._backoff_since: Optional[float] = None
        self._a_lp: Optional[NDArray] = None
        self._jerk = 0.0
        self._env_since: Optional[float] = None
        self._gap_s = 0.0

    def retune(self, config: ControllerConfig) -> None:
        """Take new gains from the next step on, keeping every state (bumpless).

        The mode, timers, ``sigma``, the filters and the references carry over; ``R_v`` and
        the mass are structural and must not change (they would change the frames).

        Raises:
            ConfigError: when ``config`` changes ``r_v`` or ``mass_kg``.
        """
        if config.r_v != self.config.r_v or config.mass_kg != self.config.mass_kg:
            raise ConfigError('retune: r_v and mass_kg are structural and cannot change at '
                              'run time')
        self.config = config
        self.lam, self.gam = config.Lambda, config.Gamma
        self.filter.retune(self.gam, config.M)
        self.force_filter.tau_s = float(config.force_filter_tau_s)

    @property
    def f_abort_n(self) -> float:
        """Return the abort threshold: ``mission.f_abort_n``, or ``2 h*_z`` when it is 0."""
        f = self.mission.f_abort_n
        return f if f > 0.0 else 2.0 * float(self.config.h_star[2])

    # ----- commands (services) -------------------------------------------------------
    def start(self, reason: str = 'start requested') -> Tuple[bool, str]:
        """Request POSITIONING (from IDLE, HOLD, HANDOVER or DONE)."""
        if self.mode in (IDLE, HOLD, HANDOVER, DONE):
            self._pending.append((POSITIONING, reason))
            return True, f'{self.mode} -> POSITIONING'
        return False, f'cannot start in mode {self.mode}'

    def abort(self, reason: str = 'abort requested') -> Tuple[bool, str]:
        """Request RETREAT from any flying mode."""
        if self.mode in (POSITIONING, CONTACT, SLIDING, HOLD):
            self._pending.append((RETREAT, reason))
            return True, f'{self.mode} -> RETREAT'
        return False, f'nothing to abort in mode {self.mode}'

    def rejoin(self, reason: str) -> Tuple[bool, str]:
        """Enter HANDOVER from IDLE: restarted on a vehicle in flight (``uam_control.rejoin``)."""
        if self.mode == IDLE and not self._pending:
            self._pending.append((HANDOVER, reason))
            return True, 'IDLE -> HANDOVER'
        return False, f'not rejoining in mode {self.mode}'

    def teach(self, on: bool) -> Tuple[bool, str]:
        """Enter TEACH (from IDLE, DONE, HOLD or HANDOVER) or leave it to IDLE."""
        if on and self.mode in (IDLE, DONE, HOLD, HANDOVER):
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
            if self._touch_z is not None:
                q[2] = self._touch_z
                return q, zero, zero
            z, z_dot = approach_depth(t_s - self._t.mode_since, self._approach_z0,
                                      m.contact_depth_m, m)
            if self.last_good_q is not None and z_dot < 0.0:
                # never lead the vehicle by more than ``APPROACH_LEAD_S`` of the ramp's speed:
                # a vehicle held back (wind, a lagging observer) then closes in at the ramp's
                # speed, not at whatever speed its accumulated lag would command
                lead = max(APPROACH_LEAD_MIN_M, -z_dot * APPROACH_LEAD_S)
                z = max(z, float(self.last_good_q[2]) - lead)
            q[2] = z
            return q, np.array([0.0, 0.0, z_dot]), zero
        if self.mode == SLIDING:
            return sliding_reference(self.trajectory, t_s - self._t.mode_since,
                                     m.slide_ramp_s)
        if self.mode in (RETREAT, DONE, HOLD) and self._ramp is not None:
            q, qd = self._ramp.sample(t_s)
            return q, qd, zero
        return self._hold_target(), zero, zero

    def _hold_target(self) -> NDArray:
        """Return where HOLD, RETREAT and DONE go: the last good reference, moved back."""
        m = self.mission
        q = self._last_q_star.copy()
        q[2] = m.retreat_depth_m if self.mode in (RETREAT, DONE) else \
            m.contact_depth_m + m.standoff_m
        return q

    def _start_ramp(self, t_s: float) -> None:
        """Start the speed-limited reference of HOLD / RETREAT from the last image."""
        start = self.last_good_q if self.last_good_q is not None else self._last_q_star
        self._ramp = _Ramp(t_s, start, self._hold_target(), self.mission.backoff_speed_mps)

    # ----- the machine ------------------------------------------------------------------
    def _enter(self, t_s: float, mode: str, reason: str) -> Tuple[float, str, str]:
        if self.mode in (POSITIONING, CONTACT, SLIDING):
            self._last_q_star = self._reference(t_s)[0]
        prev = self.mode
        near = self._near_contact()
        self.mode = mode
        self._t = _Timers(mode_since=t_s, in_contact=self._t.in_contact and mode == SLIDING)
        if mode in COMMANDING and prev not in COMMANDING:
            self._commanding_since = t_s
        self._ramp = None
        self._touch_z = None
        self._env_since = None
        if mode == CONTACT:
            self.filter.reset()
            self._approach_z0 = float(self._last_q_star[2]) if prev == POSITIONING else \
                self._approach_reference()[2]
        if mode == DONE and prev == RETREAT:
            self._ramp = _Ramp(t_s, self._hold_target(), self._hold_target(), 1.0)
        self._backoff_since = t_s if mode == HOLD and near and not self._seeing(t_s) else None
        if mode in (HOLD, RETREAT) and self._seeing(t_s):
            self._start_ramp(t_s)
        entry = (t_s, mode, f'{prev} -> {mode}: {reason}')
        self.log.entries.append(entry)
        return entry

    def _seeing(self, t_s: float) -> bool:
        """Return True when the last step had an image."""
        return self._t_last_q is not None and self._t_last_q == t_s

    def _near_contact(self) -> bool:
        return self.mode in (CONTACT, SLIDING) or \
            self._h_lp > 0.5 * self.mission.f_detect_n

    def _blind_s(self, t_s: float) -> float:
        """Return the time since the last image, or since commanding began if later."""
        last = -math.inf if self._t_last_q is None else self._t_last_q
        return t_s - max(last, self._commanding_since)

    def _failsafe(self, inp: ControlInput, have_q: bool) -> Optional[Tuple[str, str]]:
        m = self.mission
        t_s = inp.t_s
        if self.mode not in COMMANDING:
            return None
        if self._h_lp > self.f_abort_n and self.mode != RETREAT and \
                not (self.mode == HOLD and self._backoff_since is not None):
            text = f'contact force {self._h_lp:.2f} N (low-passed) above f_abort ' \
                   f'{self.f_abort_n:g} N'
            return (RETREAT, text) if have_q else (HOLD, text + ', no image: backing off')
        blind = self._blind_s(t_s)
        if not have_q and blind >= m.t_hold_max_s - 1e-9:
            return HANDOVER, (f'no image for {blind:.2f} s (t_hold_max {m.t_hold_max_s:g} s): '
                              'handing the vehicle to the autopilot hold')
        if self.mode == HOLD:
            if t_s - self._t.mode_since > m.t_hold_resume_s:
                return HANDOVER, (f'HOLD could not resume within {m.t_hold_resume_s:g} s: '
                                  'handing the vehicle to the autopilot hold')
            return None
        if self._near_contact() and self._gap_s > m.t_lost_contact_s:
            # this controller itself did not run (a stalled process): its sigma, filters and
            # reference jumped over the gap, so in contact it backs off first
            return HOLD, (f'no control step for {self._gap_s:.2f} s near the surface: '
                          'backing off')
        if inp.attitude_age_s > m.t_stale_s:
            return HOLD, f'attitude data stale ({inp.attitude_age_s:.2f} s)'
        if inp.force_age_s > m.t_stale_s:
            return HOLD, f'force data stale ({inp.force_age_s:.2f} s)'
        if max(map(abs, np.asarray(inp.d_hat_w, dtype=float).tolist())) >= \
                self.config.d_hat_limit_n:
            return HOLD, 'disturbance estimate at its bound'
        near = self._near_contact()
        t_lost = m.t_lost_contact_s if near else m.t_lost_s
        if self._t.lost_since is not None and t_s - self._t.lost_since > t_lost:
            name = 't_lost_contact' if near else 't_lost'
            return HOLD, f'tag lost for more than {name} = {t_lost:g} s' + (
                ' near the surface: backing off' if near else '')
        return None

    def _progress(self, t_s: float, dt: float, err: Errors, e_f: NDArray, h: NDArray,
                  inp: ControlInput, have_q: bool) -> Optional[Tuple[str, str]]:
        m = self.mission
        tm = self._t
        if self.mode == POSITIONING and have_q:
            if self._settled(t_s, err):
                return CONTACT, 'settled at the stand-off'
        elif self.mode == HOLD and have_q:
            fresh = inp.attitude_age_s <= m.t_stale_s and inp.force_age_s <= m.t_stale_s
            if self._ramp is not None and self._ramp.done(t_s) and fresh and \
                    self._settled(t_s, err):
                return POSITIONING, 'tag back and settled: resuming'
        elif self.mode == HANDOVER:
            if not (m.auto_resume and have_q and inp.q_dot is not None and
                    float(np.linalg.norm(inp.q_dot)) < m.resume_rate_mps):
                tm.track_since = None
                return None
            tm.track_since = t_s if tm.track_since is None else tm.track_since
            if t_s - tm.track_since >= m.t_resume_s:
                return POSITIONING, f'auto_resume: tag tracked and still for {m.t_resume_s:g} s'
        elif self.mode == CONTACT:
            if not tm.in_contact:
                if h[2] > m.f_detect_n:
                    if self._touch_z is None:            # stop the approach where it touches
                        self._touch_z = float(self._reference(t_s)[0][2])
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
            if t_s - tm.mode_since >= self.trajectory.duration_s + 0.5 * m.slide_ramp_s:
                return RETREAT, 'trajectory finished'
        elif self.mode == RETREAT:
            if t_s - tm.mode_since >= m.retreat_time_s:
                return DONE, 'retreated'
        return None

    def _settled(self, t_s: float, err: Errors) -> bool:
        """Advance the settle timer; return True once |e| < tol for ``t_settle_s``."""
        tm = self._t
        if np.linalg.norm(err.e) < self.mission.tol_m:
            tm.settle_since = t_s if tm.settle_since is None else tm.settle_since
            return t_s - tm.settle_since >= self.mission.t_settle_s
        tm.settle_since = None
        return False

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

    def _envelope(self, t_s: float, dt: float, f_w: NDArray, accel: NDArray,
                  err: Errors) -> Optional[str]:
        """Return why the command leaves the safety envelope, or None."""
        m = self.mission
        a = np.asarray(accel, dtype=float)
        if self._a_lp is None or dt <= 0.0:
            self._a_lp = a.copy() if self._a_lp is None else self._a_lp
            self._jerk = 0.0
        else:
            a_new = self._a_lp + (1.0 - math.exp(-dt / m.env_filter_s)) * (a - self._a_lp)
            self._jerk = float(np.linalg.norm(a_new - self._a_lp)) / dt
            self._a_lp = a_new
        f_n = float(np.linalg.norm(f_w))
        tilt = math.acos(max(-1.0, min(1.0, float(f_w[2]) / f_n))) if f_n > 0.0 else 0.0
        e_n = float(np.linalg.norm(err.e))
        if self._t.e_entry is None:
            self._t.e_entry = e_n
        if tilt > m.env_tilt_rad:
            return f'commanded tilt {tilt:.2f} rad above {m.env_tilt_rad:g} rad'
        f_env = m.env_thrust_frac * self.config.thrust.f_max_n
        if f_n > f_env:
            return f'commanded thrust {f_n:.1f} N above {f_env:.1f} N'
        a_n = float(np.linalg.norm(a))
        if a_n > m.env_accel_mps2:
            return f'commanded acceleration {a_n:.2f} m/s^2 above {m.env_accel_mps2:g} m/s^2'
        v_n = float(np.linalg.norm(err.e_dot))
        if v_n > m.env_speed_mps:
            return f'image error rate {v_n:.2f} m/s above {m.env_speed_mps:g} m/s'
        if self._jerk > m.env_jerk_mps3:
            return f'commanded acceleration rate {self._jerk:.1f} m/s^3 above ' \
                   f'{m.env_jerk_mps3:g} m/s^3'
        if e_n > self._t.e_entry + m.env_distance_m:
            return f'image error {e_n:.3f} m grew beyond {m.env_distance_m:g} m from ' \
                   f'{self._t.e_entry:.3f} m'
        return None

    def step(self, inp: ControlInput) -> ControlOutput:
        """Run one control step on ``inp`` and return the command."""
        t_s = inp.t_s
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        self._gap_s = dt
        f_e = self.force_filter.update(dt, inp.f_e_w)
        h = tool_force_in_v(self.r_v, f_e)
        if dt > 0.0:
            self._h_lp += (1.0 - math.exp(-dt / self.mission.t_abort_s)) * (h[2] - self._h_lp)
        have_q = inp.q is not None and inp.q_dot is not None
        if have_q:
            self.last_good_q = np.asarray(inp.q, dtype=float)
            self._last_q_dot = np.asarray(inp.q_dot, dtype=float)
            self._t_last_q = t_s
        transition = None
        for mode, reason in self._pending:
            transition = self._enter(t_s, mode, reason)
        self._pending.clear()
        if have_q:
            self._t.lost_since = None
        elif self._t.lost_since is None:
            self._t.lost_since = t_s

        out = None
        for attempt in range(4):
            # failsafes first (again after a transition: HOLD may already be over), then
            # the mode's own progress (first pass only), then the command and its envelope
            nxt = self._failsafe(inp, have_q) if attempt < 3 else None
            e_f = h - self._h_star_now(t_s)
            q_star, qd_star, qdd_star = self._reference(t_s)
            err = image_errors(inp.q, inp.q_dot, q_star, qd_star) if have_q else \
                Errors(np.zeros(3), np.zeros(3))
            if nxt is None and attempt == 0:
                nxt = self._progress(t_s, dt, err, e_f, h, inp, have_q)
            if nxt is not None:
                transition = self._enter(t_s, *nxt)
                continue
            out = self._command(t_s, dt, inp, have_q, f_e, h, e_f, err, q_star, qdd_star)
            if out.f_w is None or out.blind or attempt == 3:
                break
            reason = self._envelope(t_s, dt, out.f_w, out.accel_v, err)
            if reason is None:
                self._env_since = None
                break
            self._env_since = t_s if self._env_since is None else self._env_since
            if t_s - self._env_since < self.mission.env_time_s:
                break
            self._env_since = None
            transition = self._enter(t_s, RETREAT if self.mode in (CONTACT, SLIDING) else
                                     HANDOVER, f'safety envelope: {reason}')
            out = None
        if out is None:
            out = self._command(t_s, dt, inp, have_q, f_e, h, e_f, err, q_star, qdd_star)
        out.transition = transition
        out.q_star_dot = qd_star
        if out.f_w is not None and not out.blind:
            a = 1.0 - math.exp(-dt / HOVER_FILTER_S) if dt > 0.0 else 0.0
            self.f_hover_n += a * (float(out.f_w[2]) + float(f_e[2]) - self.f_hover_n)
        elif out.f_w is None and inp.d_hat_w is not None and np.all(np.isfinite(inp.d_hat_w)):
            # nobody commands (IDLE, HANDOVER, DONE): the thrust that holds is the one the
            # autopilot's hold flies, as the disturbance estimate shows it (m g - d_hat_z);
            # a HOLD right after the start then hovers on it, not on m g alone (seen: a
            # blind HOLD 0.1 s after the start sank onto the blade at 14.7 N of 16.5 N)
            self.f_hover_n = self.config.mass_kg * GRAVITY_MPS2 - float(inp.d_hat_w[2])
        return out

    def _command(self, t_s: float, dt: float, inp: ControlInput, have_q: bool,
                 f_e: NDArray, h: NDArray, e_f: NDArray, err: Errors, q_star: NDArray,
                 qdd_star: NDArray) -> ControlOutput:
        """Return the command of the current mode (no transition here)."""
        if self.mode not in COMMANDING:
            return ControlOutput(None, self.mode, q_star, err.e, e_f, np.zeros(3))
        d_hat = np.asarray(inp.d_hat_w, dtype=float)
        contact_axis = self.mode in (CONTACT, SLIDING)
        approaching = self.mode == CONTACT and self._touch_z is None
        if contact_axis and not approaching:
            sigma = self.filter.update(dt, e_f)
        else:
            sigma = self.filter.sigma      # frozen until the touch: the approach tracks q*
        if not have_q and self.mode == HOLD:
            return self._blind_command(t_s, q_star, err, e_f)
        if not have_q:
            # a frame merely late (before HOLD): brake the last rate, cancelling d_hat
            accel = self._brake_accel(t_s)
            f_w = thrust_vector(accel, self.r_v, self.config.mass_kg, f_e, d_hat)
            return ControlOutput(f_w, self.mode, q_star, err.e, e_f, accel, blind=True)
        if self.mode == HOLD and self._ramp is None:
            self._start_ramp(t_s)                  # the tag came back in a blind HOLD
            q_star, qd_star = self._ramp.sample(t_s)
            err = image_errors(inp.q, inp.q_dot, q_star, qd_star)
        c = self.config
        if not self.feedforward:
            qdd_star = np.zeros(3)
        a_pos = self.positioning(err, qdd_star, c.k_c, c.gamma)
        if contact_axis and not approaching:
            a_imp = impedance_accel(err, sigma, e_f, qdd_star, c.k_r, self.lam, self.gam, c.M)
            accel = hybrid_accel(a_pos, a_imp, SELECT_PLANE)
        else:
            # before the touch the approach tracks its speed-limited reference on every
            # axis: the impedance's force term would push ahead of it
            accel = hybrid_accel(a_pos, a_pos, SELECT_ALL)
        f_w = thrust_vector(accel, self.r_v, c.mass_kg, f_e, d_hat)
        return ControlOutput(f_w, self.mode, q_star, err.e, e_f, accel)

    def _brake_accel(self, t_s: float) -> NDArray:
        """Return the blind braking ``a = k q_dot_last exp(-k t_blind)`` (q_ddot = -a)."""
        k = self.mission.blind_brake_1ps
        if k <= 0.0 or self._t_last_q is None:
            return np.zeros(3)
        return k * math.exp(-k * max(0.0, t_s - self._t_last_q)) * self._last_q_dot

    def _blind_command(self, t_s: float, q_star: NDArray, err: Errors,
                       e_f: NDArray) -> ControlOutput:
        """Level hover at the thrust that last held, plus the back-off along the normal."""
        a_away = 0.0 if self._backoff_since is None else \
            backoff_accel(t_s - self._backoff_since, self.mission)
        # away from the surface is +q_z: q_ddot = -a, so a = -a_away e3 (V)
        accel = np.array([0.0, 0.0, -a_away]) + self._brake_accel(t_s)
        f_w = self.config.mass_kg * (self.r_v @ accel) + self.f_hover_n * E3
        return ControlOutput(f_w, self.mode, q_star, err.e, e_f, accel, blind=True)
