"""The bridge's hold rule (``uam_bridge.authority``) on a virtual clock, both flavours.

A ``BridgeLink`` with its ``FlightAuthority`` against the simulated autopilot over UDP
loopback (as test_bridge_link.py): both ends take the time as an argument and the test
drives them on a virtual clock, so no DDS and no scheduling enter the result. Nobody flies
the vehicle open loop: the intent alone holds, commands fly in offboard, the end of the
commands (watchdog, HANDOVER, DONE) holds again, and a bridge started on a flying vehicle
reads its mode and switches nothing because it started.
"""

import time

import numpy as np
import pytest

from uam_bridge.authority import controller_mode_name, FlightAuthority, Flying
from uam_bridge.link import BridgeLink, LinkConfig
from uam_common.geometry import rot_z
from uam_common.thrust_model import ThrustModel
from uam_sim.bringup.processes import free_udp_port
from uam_sim.world.autopilot import SimAutopilot

MASS_KG = 1.5
WEIGHT_N = MASS_KG * 9.81
HOLD = {'px4': 'AUTO.LOITER', 'ardupilot': 'LOITER'}
OFFBOARD = {'px4': 'OFFBOARD', 'ardupilot': 'GUIDED_NOGPS'}
PILOT = {'px4': 'ALTCTL', 'ardupilot': 'ALT_HOLD'}
FLAVOURS = ('px4', 'ardupilot')


class Rig:
    """Link + rule (udpin) and a SimAutopilot (udpout) on a fresh port, on a virtual clock."""

    def __init__(self, flavour, armed_in=None, resume_offboard=True, **cfg):
        self.port = free_udp_port()
        self.model = ThrustModel(mass_kg=MASS_KG, hover_thrust=0.45)
        self.ap = SimAutopilot(f'udpout:127.0.0.1:{self.port}', flavour, self.model,
                               offboard_loss_timeout_s=0.5)
        self._t = 1000.0
        if armed_in is not None:        # the vehicle flies already (a respawned bridge)
            self.ap.armed = True
            self.ap.set_mode(armed_in, self._t)
        self.link = BridgeLink(LinkConfig(fcu_url=f'udpin:127.0.0.1:{self.port}', **cfg),
                               self.model)
        self.rule = FlightAuthority(self.link, resume_offboard)
        self.flavour = flavour
        self.force = None
        self.events = []

    def now(self):
        return self._t

    def step(self, step_s=0.002, link=True):
        now = self._t
        self.ap.poll(now, rot_z(0.2), np.zeros(3))
        if link:
            if self.force is not None:
                self.link.submit_force(self.force, now)
            self.link.spin(now)
            self.rule.step(now)
            self.events += self.rule.take_events()
        time.sleep(0.0001)              # let the loopback datagrams through
        self._t += step_s

    def run(self, duration_s, until=None, link=True):
        end = self._t + duration_s
        while self._t < end - 1e-9:
            self.step(link=link)
            if until is not None and until():
                return True
        return until() if until is not None else True

    def controller(self, text):
        self.rule.on_controller_mode(text, self.now())

    def connect(self):
        assert self.run(3.0, lambda: self.link.link_alive and self.link.attitude is not None)

    def arm_with_intent(self):
        self.connect()
        t = self.link.request_arm(True, self.now())
        assert self.run(2.0, lambda: t.done and self.link.armed) and t.accepted
        ticket = self.rule.set_intent(True, self.now())
        if ticket is not None:
            assert self.run(2.0, lambda: ticket.done) and ticket.accepted, ticket.result_text
        assert self.rule.intent
        self.controller('IDLE: start-up')

    def fly_commands(self):
        """Start commanding as the controller; return the virtual time to the offboard mode."""
        self.controller('POSITIONING: start service')
        self.force = np.array([0.5, 0.0, WEIGHT_N])
        t0 = self.now()
        assert self.run(1.0, lambda: self.ap.mode == OFFBOARD[self.flavour]), self.events
        return self.now() - t0

    def offboard_requests_sent(self):
        return self.rule.offboard_requests

    def close(self):
        self.link.close()
        self.ap.close()


@pytest.fixture
def rig():
    made = []

    def make(*args, **kwargs):
        made.append(Rig(*args, **kwargs))
        return made[-1]
    yield make
    for r in made:
        r.close()


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_the_intent_without_commands_leaves_the_hold_flying(rig, flavour):
    r = rig(flavour)
    r.arm_with_intent()
    # fcu/offboard true put the autopilot in its hold (PX4 from POSCTL, ArduPilot stays)
    assert r.ap.mode == HOLD[flavour]
    tx0 = r.link.tx.setpoints
    r.run(3.0)
    assert r.ap.mode == HOLD[flavour] and r.rule.flying is Flying.HOLD
    assert r.rule.want is Flying.HOLD and r.rule.offboard_requests == 0
    assert r.ap.setpoint() is None               # nothing of ours is flown ...
    assert r.link.tx.setpoints - tx0 > 100       # ... but the stream runs (PX4's 1 s rule)
    assert r.ap.stream_duration_s(r.now()) > 2.0


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_commands_are_flown_in_offboard_at_once(rig, flavour):
    r = rig(flavour)
    r.arm_with_intent()
    r.run(1.5)
    lag_s = r.fly_commands()
    # the first command switches: no 1 s pre-stream wait, no command lost for long
    assert lag_s <= 0.02, (lag_s, r.events)
    assert r.rule.offboard_requests == 1
    r.run(0.05)
    thrust_n, _ = r.ap.setpoint()
    assert thrust_n == pytest.approx(float(np.linalg.norm(r.force)), rel=1e-4)
    assert r.rule.flying is Flying.OFFBOARD and r.rule.want is Flying.OFFBOARD
    assert any('after its first command' in e for e in r.events), r.events
    assert any("the controller's commands fly" in e for e in r.events), r.events


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_commands_that_stop_hand_the_vehicle_to_the_hold(rig, flavour):
    r = rig(flavour, command_timeout_s=0.2, failsafe_timeout_s=1.0)
    r.arm_with_intent()
    r.run(1.5)
    r.fly_commands()
    r.force = None                  # the controller's process died
    t_stop = r.now()
    assert r.run(0.9, lambda: r.ap.mode != OFFBOARD[flavour]) is False
    assert r.run(0.5, lambda: r.ap.mode == HOLD[flavour])
    assert r.now() - t_stop == pytest.approx(1.0, abs=0.02)
    assert r.rule.flying is Flying.HOLD and r.rule.intent


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_handover_and_done_hand_over_while_commands_still_flow(rig, flavour):
    r = rig(flavour)
    r.arm_with_intent()
    r.run(1.5)
    r.fly_commands()
    r.controller('HANDOVER: no image for 1.00 s (t_hold_max 1 s)')
    t0 = r.now()
    assert r.run(0.5, lambda: r.ap.mode == HOLD[flavour]), r.events
    assert r.now() - t0 <= 0.02
    r.run(0.5)
    assert r.ap.mode == HOLD[flavour]            # fresh commands do not override HANDOVER
    # controller/start again: the intent survived the hand-over (resume_offboard)
    assert r.fly_commands() <= 0.02
    r.controller('DONE: RETREAT -> DONE: retreated')
    assert r.run(0.5, lambda: r.ap.mode == HOLD[flavour]), r.events
    r.run(1.0)
    assert r.ap.mode == HOLD[flavour] and r.rule.want is Flying.HOLD
    assert 'DONE' in r.rule.reason


def test_without_resume_offboard_a_handover_ends_the_intent(rig):
    r = rig('px4', resume_offboard=False)
    r.arm_with_intent()
    r.run(1.5)
    r.fly_commands()
    r.controller('HANDOVER: safety envelope')
    assert r.run(0.5, lambda: r.ap.mode == 'AUTO.LOITER')
    assert not r.rule.intent
    r.controller('POSITIONING: start service')
    r.run(1.0)
    assert r.ap.mode == 'AUTO.LOITER' and r.rule.offboard_requests == 1


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_a_pilot_mode_change_ends_the_intent(rig, flavour):
    r = rig(flavour)
    r.arm_with_intent()
    r.run(1.5)
    r.fly_commands()
    r.ap.set_mode(PILOT[flavour], r.now())       # the pilot takes over on the RC
    assert r.run(2.0, lambda: not r.rule.intent), r.events
    r.run(1.0)
    assert r.ap.mode == PILOT[flavour] and r.rule.offboard_requests == 1
    assert r.rule.hold_requests == (1 if flavour == 'px4' else 0)   # only the intent's


def test_px4_leaving_offboard_by_itself_is_not_fought(rig):
    r = rig('px4')
    r.arm_with_intent()
    r.run(1.5)
    r.fly_commands()
    r.run(0.7, link=False)          # the bridge stalls: PX4's offboard loss -> AUTO.LOITER
    assert r.ap.mode == 'AUTO.LOITER' and r.ap.counters.offboard_losses == 1
    r.run(1.5)                      # commands flow again: not asked again this episode
    assert r.ap.mode == 'AUTO.LOITER' and r.rule.offboard_requests == 1, r.events
    assert any('by itself' in e for e in r.events)
    r.controller('HANDOVER: attitude data stale')
    r.run(0.1)
    assert r.fly_commands() <= 0.02              # a new start flies again
    assert r.rule.offboard_requests == 2


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_a_bridge_started_on_a_vehicle_in_offboard_keeps_flying_its_commands(rig, flavour):
    r = rig(flavour, armed_in=OFFBOARD[flavour])
    r.controller('SLIDING: CONTACT -> SLIDING: force settled')
    r.force = np.array([0.0, 0.3, WEIGHT_N])      # the controller never stopped
    r.connect()
    r.run(2.0)
    assert r.link.armed and r.link.mode == OFFBOARD[flavour]
    assert r.link.mode_request is None            # no mode switched because it started
    assert r.rule.intent and r.rule.flying is Flying.OFFBOARD
    thrust_n, _ = r.ap.setpoint()
    assert thrust_n == pytest.approx(float(np.linalg.norm(r.force)), rel=1e-4)
    assert any('started on an armed vehicle' in e for e in r.events), r.events


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_a_bridge_started_on_a_vehicle_in_offboard_with_nobody_commanding_holds(rig,
                                                                                flavour):
    r = rig(flavour, armed_in=OFFBOARD[flavour], failsafe_timeout_s=1.0)
    r.ap.offboard_loss_timeout_s = 60.0          # so that only the bridge can switch
    assert r.run(3.0, lambda: r.link.link_alive)
    t_up = r.now()                               # the first heartbeat
    assert r.run(0.8, lambda: r.link.mode_request is not None) is False
    assert r.run(1.0, lambda: r.ap.mode == HOLD[flavour]), r.events
    assert r.now() - t_up == pytest.approx(1.0, abs=0.05)
    assert r.rule.flying is Flying.HOLD


@pytest.mark.parametrize('flavour', FLAVOURS)
def test_a_bridge_started_on_a_vehicle_in_its_hold_leaves_the_hold_flying(rig, flavour):
    r = rig(flavour, armed_in=HOLD[flavour])
    r.controller('SLIDING: CONTACT -> SLIDING: force settled')
    r.force = np.array([0.0, 0.3, WEIGHT_N])      # a controller that commands (no intent)
    r.connect()
    r.run(3.0)
    assert r.link.armed and r.link.mode == HOLD[flavour] and r.ap.mode == HOLD[flavour]
    assert r.link.mode_request is None and not r.rule.intent
    assert r.rule.flying is Flying.HOLD and 'intent' in r.rule.reason
    # the operator gives the intent again: the commands fly
    assert r.rule.set_intent(True, r.now()) is None
    assert r.run(0.5, lambda: r.ap.mode == OFFBOARD[flavour]), r.events


def test_a_disarm_ends_the_intent(rig):
    r = rig('px4')
    r.arm_with_intent()
    t = r.link.request_arm(False, r.now())
    assert r.run(2.0, lambda: t.done and not r.link.armed)
    r.run(0.1)
    assert not r.rule.intent and r.rule.flying is Flying.NONE


def test_controller_mode_name():
    assert controller_mode_name('HANDOVER: no image for 1.00 s') == 'HANDOVER'
    assert controller_mode_name('IDLE') == 'IDLE'
