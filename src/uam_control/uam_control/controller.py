"""Hybrid visual positioning / impedance controller with its mode machine (DESIGN §7-§8).

``HybridController.step`` takes one control-rate sample (image moments, their rate, the
measured contact force, the disturbance estimate, data ages) and returns the thrust vector
in W with the mode and errors. The node ``hybrid_controller`` and the headless evaluation
both run this class.

Modes (``uam_common.modes.Mode``): ``IDLE -> POSITIONING -> CONTACT -> SLIDING -> RETREAT
-> DONE``, plus ``TEACH`` (records q, commands nothing), ``HOLD`` and ``HANDOVER``
(failsafes, docs/safety.md):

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
so the contact onset stays under 1.5 h*. The references are ``uam_control.references``'; the
safety envelope (``uam_control.envelope``) is checked in every mode that commands with the
image, and leaving it gives RETREAT from CONTACT / SLIDING and HANDOVER otherwise. A step
runs the failsafes, then the mode's own handler (one per mode: the next mode and its reason,
or None), then the command (``HybridController._settle``).

Names of the paper's symbols (here, in ``references`` and ``envelope``) are written as the
paper writes them: Latin letters keep their case (``M``, ``R_v``, ``h``, ``q``); Greek
letters are spelled out, lower case for a lower-case letter (``gamma`` of (26), ``sigma``
of (32)), capitalised with a trailing underscore for an upper-case one (``Lambda_``,
``Gamma_``: the impedance roots (33)-(34)), so no two quantities differ by case alone or by
an abbreviation. ``_star`` marks the desired value, ``_dot`` / ``_ddot`` time derivatives,
``_hat`` an estimate; the frame comes last (``f_e_w``, ``d_hat_w``). A quantity has one name,
its array (``R_v`` (3, 3), ``h_star`` (3,)); the settings' plain numbers (``config.r_v``
rows, ``config.h_star_n``) are read only through the config's array properties.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, Dict, List, NamedTuple, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.dynamics import tool_force_in_v
from uam_common.errors import ConfigError
from uam_common.geometry import E3, GRAVITY_MPS2
from uam_common.modes import COMMANDING, Mode, MODES  # noqa: F401 (MODES re-exported)

from .config import ControllerConfig, MissionConfig
from .envelope import SafetyEnvelope
from .laws import (Errors, ForceFilter, hybrid_accel, image_errors, impedance_accel,
                   ImpedanceFilter, positioning_accel, SELECT_ALL, SELECT_PLANE,
                   thrust_vector)
from .references import (approach_pose, backoff_accel, contact_force_reference,
                         contact_reference, Ramp, sliding_reference)
from .trajectory import Trajectory

# the members under their own names (uam_common.modes.Mode)
IDLE, POSITIONING, CONTACT, SLIDING, RETREAT, DONE, TEACH, HOLD, HANDOVER = MODES
HOVER_FILTER_S = 1.0      # low-pass of the thrust that holds (f_z + f_e,z) for blind HOLD
MAX_TRANSITIONS = 3       # transitions one step may make before it commands
Next = Optional[Tuple[Mode, str]]     # a handler's answer: the next mode and why, or None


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
    mode: Mode
    q_star: NDArray
    e: NDArray
    e_f: NDArray
    accel_v: NDArray
    transition: Optional[Tuple[float, Mode, str]] = None
    blind: bool = False
    q_star_dot: Optional[NDArray] = None


@dataclass
class ModeLog:
    """Every transition as ``(t_s, mode, reason)``."""

    entries: List[Tuple[float, Mode, str]] = field(default_factory=list)


@dataclass
class _Timers:
    """The timers of the current mode (new ones at every transition)."""

    settle_since: Optional[float] = None
    detect_since: Optional[float] = None
    force_since: Optional[float] = None
    lost_since: Optional[float] = None
    mode_since: float = 0.0
    in_contact: bool = False
    contact_since: Optional[float] = None
    e_f_lp: float = 0.0
    track_since: Optional[float] = None   # HANDOVER: tag tracked and still since


class _Sample(NamedTuple):
    """One step's filtered inputs: ``f_e_w`` low-passed (W), ``h`` the tool force in V."""

    t_s: float
    dt_s: float
    inp: ControlInput
    have_q: bool
    f_e_w: NDArray
    h: NDArray


class _Frame(NamedTuple):
    """The mode's reference and errors at one step (recomputed after a transition)."""

    e_f: NDArray
    q_star: NDArray
    q_star_dot: NDArray
    q_star_ddot: NDArray
    err: Errors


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
        self.R_v = config.R_v
        self.Lambda_, self.Gamma_ = config.Lambda, config.Gamma
        self.filter = ImpedanceFilter(self.Gamma_, config.M)
        self.force_filter = ForceFilter(config.force_filter_tau_s)
        self.envelope = SafetyEnvelope()
        self.mode = IDLE
        self.log = ModeLog()
        self._t = _Timers()
        self._t_prev: Optional[float] = None
        self._pending: List[Tuple[Mode, str]] = []
        self._last_q_star = approach_pose(mission)
        self.last_good_q: Optional[NDArray] = None
        self._last_q_dot = np.zeros(3)
        self._t_last_q: Optional[float] = None
        self._commanding_since = -math.inf
        self._h_lp = 0.0
        self.f_hover_n = config.mass_kg * GRAVITY_MPS2   # the thrust that last held, N
        self._ramp: Optional[Ramp] = None
        self._approach_z0 = 0.0
        self._touch_z: Optional[float] = None
        self._backoff_since: Optional[float] = None
        self._gap_s = 0.0
        # one handler per mode: its own progress (the failsafes come before it)
        self._handlers: Dict[Mode, Callable[[_Sample, _Frame], Next]] = {
            POSITIONING: self._progress_positioning, CONTACT: self._progress_contact,
            SLIDING: self._progress_sliding, RETREAT: self._progress_retreat,
            HOLD: self._progress_hold, HANDOVER: self._progress_handover}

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
        self.Lambda_, self.Gamma_ = config.Lambda, config.Gamma
        self.filter.retune(self.Gamma_, config.M)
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
    def _reference(self, t_s: float) -> Tuple[NDArray, NDArray, NDArray]:
        """Return the current mode's ``(q*, q*_dot, q*_ddot)`` at ``t_s`` (V)."""
        zero = np.zeros(3)
        if self.mode == POSITIONING:
            return approach_pose(self.mission), zero, zero
        if self.mode == CONTACT:
            q_z = None if self.last_good_q is None else float(self.last_good_q[2])
            q_star, q_star_dot = contact_reference(t_s - self._t.mode_since, self._approach_z0,
                                                   self._touch_z, q_z, self.mission)
            return q_star, q_star_dot, zero
        if self.mode == SLIDING:
            return sliding_reference(self.trajectory, t_s - self._t.mode_since,
                                     self.mission.slide_ramp_s)
        if self.mode in (RETREAT, DONE, HOLD) and self._ramp is not None:
            q_star, q_star_dot = self._ramp.sample(t_s)
            return q_star, q_star_dot, zero
        return self._hold_target(), zero, zero

    def _hold_target(self) -> NDArray:
        """Return where HOLD, RETREAT and DONE go: the last good reference, moved back."""
        m = self.mission
        q_star = self._last_q_star.copy()
        q_star[2] = m.retreat_depth_m if self.mode in (RETREAT, DONE) else \
            m.contact_depth_m + m.standoff_m
        return q_star

    def _start_ramp(self, t_s: float) -> None:
        """Start the speed-limited reference of HOLD / RETREAT from the last image."""
        start = self.last_good_q if self.last_good_q is not None else self._last_q_star
        self._ramp = Ramp(t_s, start, self._hold_target(), self.mission.backoff_speed_mps)

    def _frame(self, s: _Sample) -> _Frame:
        """Return the current mode's reference and errors for the sample ``s``."""
        h_star = self.config.h_star.copy()
        if self.mode == CONTACT:     # reduced while approaching, ramped after the onset
            onset_s = s.t_s - self._t.contact_since if self._t.in_contact else None
            h_star = contact_force_reference(h_star, onset_s, self.mission)
        e_f = s.h - h_star
        q_star, q_star_dot, q_star_ddot = self._reference(s.t_s)
        err = image_errors(s.inp.q, s.inp.q_dot, q_star, q_star_dot) if s.have_q else \
            Errors(np.zeros(3), np.zeros(3))
        return _Frame(e_f, q_star, q_star_dot, q_star_ddot, err)

    # ----- the machine ------------------------------------------------------------------
    def _enter(self, t_s: float, mode: Mode, reason: str) -> Tuple[float, Mode, str]:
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
        self.envelope.enter_mode()
        if mode == CONTACT:
            self.filter.reset()
            self._approach_z0 = float(self._last_q_star[2]) if prev == POSITIONING else \
                approach_pose(self.mission)[2]
        if mode == DONE and prev == RETREAT:
            self._ramp = Ramp(t_s, self._hold_target(), self._hold_target(), 1.0)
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

    # ----- failsafes, then one handler per mode -----------------------------------------
    def _failsafe(self, inp: ControlInput, have_q: bool) -> Next:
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

    def _progress_positioning(self, s: _Sample, fr: _Frame) -> Next:
        if s.have_q and self._settled(s.t_s, fr.err):
            return CONTACT, 'settled at the stand-off'
        return None

    def _progress_hold(self, s: _Sample, fr: _Frame) -> Next:
        if not s.have_q:
            return None
        m = self.mission
        fresh = s.inp.attitude_age_s <= m.t_stale_s and s.inp.force_age_s <= m.t_stale_s
        if self._ramp is not None and self._ramp.done(s.t_s) and fresh and \
                self._settled(s.t_s, fr.err):
            return POSITIONING, 'tag back and settled: resuming'
        return None

    def _progress_handover(self, s: _Sample, fr: _Frame) -> Next:
        m, tm, q_dot = self.mission, self._t, s.inp.q_dot
        if not (m.auto_resume and s.have_q and q_dot is not None and
                float(np.linalg.norm(q_dot)) < m.resume_rate_mps):
            tm.track_since = None
            return None
        tm.track_since = s.t_s if tm.track_since is None else tm.track_since
        if s.t_s - tm.track_since >= m.t_resume_s:
            return POSITIONING, f'auto_resume: tag tracked and still for {m.t_resume_s:g} s'
        return None

    def _progress_contact(self, s: _Sample, fr: _Frame) -> Next:
        """Detect the contact onset, then wait for the force error to settle."""
        m, tm, t_s = self.mission, self._t, s.t_s
        if not tm.in_contact:
            if s.h[2] > m.f_detect_n:
                if self._touch_z is None:            # stop the approach where it touches
                    self._touch_z = float(self._reference(t_s)[0][2])
                tm.detect_since = t_s if tm.detect_since is None else tm.detect_since
                if t_s - tm.detect_since >= m.t_detect_s:
                    tm.in_contact = True
                    tm.contact_since = t_s
                    tm.e_f_lp = float(fr.e_f[2])
                    self.filter.reset()          # sigma resets on contact onset (§7)
            else:
                tm.detect_since = None
            if not tm.in_contact and t_s - tm.mode_since > m.t_contact_timeout_s:
                return RETREAT, f'no contact within {m.t_contact_timeout_s} s'
            return None
        # the settle test looks at the low-passed force error, not at its noise, and
        # only once h* has ramped up to its final value
        tm.e_f_lp += (1.0 - math.exp(-s.dt_s / m.force_filter_s)) * \
            (float(fr.e_f[2]) - tm.e_f_lp)
        ramped = t_s - tm.contact_since >= m.t_force_ramp_s
        if ramped and abs(tm.e_f_lp) < m.force_tol_n:
            tm.force_since = t_s if tm.force_since is None else tm.force_since
            if t_s - tm.force_since >= m.t_force_settle_s:
                return SLIDING, f'force settled within {m.force_tol_n} N'
        else:
            tm.force_since = None
        return None

    def _progress_sliding(self, s: _Sample, fr: _Frame) -> Next:
        if s.t_s - self._t.mode_since >= self.trajectory.duration_s + \
                0.5 * self.mission.slide_ramp_s:
            return RETREAT, 'trajectory finished'
        return None

    def _progress_retreat(self, s: _Sample, fr: _Frame) -> Next:
        if s.t_s - self._t.mode_since >= self.mission.retreat_time_s:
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

    # ----- the step ---------------------------------------------------------------------
    def step(self, inp: ControlInput) -> ControlOutput:
        """Run one control step on ``inp`` and return the command."""
        s = self._take(inp)
        transition = None
        for mode, reason in self._pending:
            transition = self._enter(s.t_s, mode, reason)
        self._pending.clear()
        if s.have_q:
            self._t.lost_since = None
        elif self._t.lost_since is None:
            self._t.lost_since = s.t_s
        out, fr, settled = self._settle(s)
        out.transition = settled or transition
        out.q_star_dot = fr.q_star_dot
        if out.f_w is not None and not out.blind:
            a = 1.0 - math.exp(-s.dt_s / HOVER_FILTER_S) if s.dt_s > 0.0 else 0.0
            self.f_hover_n += a * (float(out.f_w[2]) + float(s.f_e_w[2]) - self.f_hover_n)
        elif out.f_w is None and inp.d_hat_w is not None and np.all(np.isfinite(inp.d_hat_w)):
            # nobody commands (IDLE, HANDOVER, DONE): the thrust that holds is the one the
            # autopilot's hold flies, as the disturbance estimate shows it (m g - d_hat_z);
            # a HOLD right after the start then hovers on it, not on m g alone (seen: a
            # blind HOLD 0.1 s after the start sank onto the blade at 14.7 N of 16.5 N)
            self.f_hover_n = self.config.mass_kg * GRAVITY_MPS2 - float(inp.d_hat_w[2])
        return out

    def _take(self, inp: ControlInput) -> _Sample:
        """Advance the clock and the input filters on ``inp``; remember the last image."""
        t_s = inp.t_s
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        self._gap_s = dt
        f_e_w = self.force_filter.update(dt, inp.f_e_w)
        h = tool_force_in_v(self.R_v, f_e_w)
        if dt > 0.0:
            self._h_lp += (1.0 - math.exp(-dt / self.mission.t_abort_s)) * (h[2] - self._h_lp)
        have_q = inp.q is not None and inp.q_dot is not None
        if have_q:
            self.last_good_q = np.asarray(inp.q, dtype=float)
            self._last_q_dot = np.asarray(inp.q_dot, dtype=float)
            self._t_last_q = t_s
        return _Sample(t_s, dt, inp, have_q, f_e_w, h)

    def _settle(self, s: _Sample
                ) -> Tuple[ControlOutput, _Frame, Optional[Tuple[float, Mode, str]]]:
        """Settle this step's mode, then command in it; return the command, frame, transition.

        Steps, at most ``MAX_TRANSITIONS`` transitions in all:

        1. the failsafes of the current mode (``_failsafe``), then, in the first round only,
           the mode's own handler (``_handlers``); a transition goes back to 1 (HOLD entered
           may already be over);
        2. the command (``_command``); one made with the image is checked against the
           envelope, and a breach that has lasted ``env_time_s`` leaves the mode
           (``_envelope_exit``) and goes back to 1;
        3. after ``MAX_TRANSITIONS`` transitions the command of the mode reached, unchecked.
        """
        transition = None
        for round_ in range(MAX_TRANSITIONS):
            fr = self._frame(s)
            nxt = self._next_mode(s, fr, with_progress=round_ == 0)       # step 1
            if nxt is None:
                out = self._command(s, fr)                                  # step 2
                nxt = self._envelope_exit(s, fr, out)
                if nxt is None:
                    return out, fr, transition
            transition = self._enter(s.t_s, *nxt)
        fr = self._frame(s)
        return self._command(s, fr), fr, transition                         # step 3

    def _next_mode(self, s: _Sample, fr: _Frame, with_progress: bool) -> Next:
        """Return the failsafes' next mode, else (``with_progress``) the mode handler's."""
        nxt = self._failsafe(s.inp, s.have_q)
        handler = self._handlers.get(self.mode)
        if nxt is None and with_progress and handler is not None:
            nxt = handler(s, fr)
        return nxt

    def _envelope_exit(self, s: _Sample, fr: _Frame, out: ControlOutput) -> Next:
        """Return the mode to leave for when the image-fed command ``out`` lasts out of bounds."""
        if out.f_w is None or out.blind:
            return None
        reason = self.envelope.lasting_breach(self.mission, self.config.thrust.f_max_n, s.t_s,
                                              s.dt_s, out.f_w, out.accel_v, fr.err)
        if reason is None:
            return None
        return (RETREAT if self.mode in (CONTACT, SLIDING) else HANDOVER,
                f'safety envelope: {reason}')

    def _command(self, s: _Sample, fr: _Frame) -> ControlOutput:
        """Return the command of the current mode (no transition here)."""
        q_star, err, e_f = fr.q_star, fr.err, fr.e_f
        if self.mode not in COMMANDING:
            return ControlOutput(None, self.mode, q_star, err.e, e_f, np.zeros(3))
        d_hat_w = np.asarray(s.inp.d_hat_w, dtype=float)
        contact_axis = self.mode in (CONTACT, SLIDING)
        approaching = self.mode == CONTACT and self._touch_z is None
        if contact_axis and not approaching:
            sigma = self.filter.update(s.dt_s, e_f)
        else:
            sigma = self.filter.sigma      # frozen until the touch: the approach tracks q*
        if not s.have_q and self.mode == HOLD:
            return self._blind_command(s.t_s, q_star, err, e_f)
        c = self.config
        if not s.have_q:
            # a frame merely late (before HOLD): brake the last rate, cancelling d_hat
            accel = self._brake_accel(s.t_s)
            f_w = thrust_vector(accel, self.R_v, c.mass_kg, s.f_e_w, d_hat_w)
            return ControlOutput(f_w, self.mode, q_star, err.e, e_f, accel, blind=True)
        if self.mode == HOLD and self._ramp is None:
            self._start_ramp(s.t_s)                # the tag came back in a blind HOLD
            q_star, q_star_dot = self._ramp.sample(s.t_s)
            err = image_errors(s.inp.q, s.inp.q_dot, q_star, q_star_dot)
        q_star_ddot = fr.q_star_ddot if self.feedforward else np.zeros(3)
        a_pos = self.positioning(err, q_star_ddot, c.k_c, c.gamma)
        if contact_axis and not approaching:
            a_imp = impedance_accel(err, sigma, e_f, q_star_ddot, c.k_r, self.Lambda_,
                                    self.Gamma_, c.M)
            accel = hybrid_accel(a_pos, a_imp, SELECT_PLANE)
        else:
            # before the touch the approach tracks its speed-limited reference on every
            # axis: the impedance's force term would push ahead of it
            accel = hybrid_accel(a_pos, a_pos, SELECT_ALL)
        f_w = thrust_vector(accel, self.R_v, c.mass_kg, s.f_e_w, d_hat_w)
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
        f_w = self.config.mass_kg * (self.R_v @ accel) + self.f_hover_n * E3
        return ControlOutput(f_w, self.mode, q_star, err.e, e_f, accel, blind=True)
