"""The simulated autopilot answers for its offboard-loss time as PX4 and ArduPilot do.

``SimAutopilot`` (udpout) against a bare pymavlink client (udpin, a ground station) on
UDP loopback: PARAM_REQUEST_READ of ``COM_OF_LOSS_T`` (PX4) / ``GUID_TIMEOUT`` (ArduPilot)
by name and by index, PARAM_REQUEST_LIST and PARAM_SET get PARAM_VALUE with its
``offboard_loss_timeout_s`` (REAL32); a name it does not have gets no answer.
"""

import time

import numpy as np
import pytest

from uam_bridge.mav import mavlink, open_connection, PacketReader
from uam_sim.bringup.processes import free_udp_port
from uam_sim.world.autopilot import SimAutopilot

PARAM = {'px4': 'COM_OF_LOSS_T', 'ardupilot': 'GUID_TIMEOUT'}


class Ground:
    """A SimAutopilot and a client on one port; ``exchange`` polls both until an answer."""

    def __init__(self, flavour, timeout_s):
        port = free_udp_port()
        self.client = open_connection(f'udpin:127.0.0.1:{port}', 115200, 255, 190)
        self.reader = PacketReader(self.client)
        self.ap = SimAutopilot(f'udpout:127.0.0.1:{port}', flavour,
                               offboard_loss_timeout_s=timeout_s)
        self.t = 0.0
        assert self.poll(lambda m: m.get_type() == 'HEARTBEAT'), 'no heartbeat'

    def poll(self, want, duration_s=1.0):
        """Poll both ends (virtual 2 ms steps) until a message ``want`` accepts; return them."""
        got = []
        for _ in range(int(duration_s / 0.002)):
            self.ap.poll(self.t, np.eye(3), np.zeros(3))
            got += [m for m in self.reader.read(lambda m: True) if want(m)]
            if got:
                return got
            self.t += 0.002
            time.sleep(0.0002)
        return got

    def values(self, duration_s=0.3):
        return self.poll(lambda m: m.get_type() == 'PARAM_VALUE', duration_s)

    def close(self):
        self.ap.close()
        self.client.close()


@pytest.fixture
def ground_factory():
    made = []

    def make(*args):
        g = Ground(*args)
        made.append(g)
        return g
    yield make
    for g in made:
        g.close()


@pytest.mark.parametrize('flavour,timeout_s', [('px4', 0.5), ('px4', 1.0), ('ardupilot', 3.0)])
def test_param_request_read_answers_the_offboard_loss_time(ground_factory, flavour, timeout_s):
    g = ground_factory(flavour, timeout_s)
    name = PARAM[flavour]
    g.client.mav.param_request_read_send(1, 1, name.encode('ascii'), -1)
    (msg,) = g.values()
    assert (msg.param_id, msg.param_type, msg.param_count, msg.param_index) == (
        name, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
    assert msg.param_value == pytest.approx(timeout_s)
    assert msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1
    # by index, and the whole list
    g.client.mav.param_request_read_send(1, 1, b'', 0)
    assert [m.param_id for m in g.values()] == [name]
    g.client.mav.param_request_list_send(1, 1)
    assert [m.param_id for m in g.values()] == [name]


@pytest.mark.parametrize('flavour', ['px4', 'ardupilot'])
def test_unknown_names_and_other_systems_get_no_answer(ground_factory, flavour):
    g = ground_factory(flavour, 0.5)
    other = PARAM['ardupilot' if flavour == 'px4' else 'px4']
    g.client.mav.param_request_read_send(1, 1, other.encode('ascii'), -1)
    g.client.mav.param_request_read_send(1, 1, b'MPC_THR_HOVER', -1)
    g.client.mav.param_request_read_send(1, 1, b'', 7)
    g.client.mav.param_request_read_send(2, 1, PARAM[flavour].encode('ascii'), -1)
    assert g.values() == [] and g.ap.counters.params_sent == 0
    g.client.mav.param_request_read_send(1, 1, PARAM[flavour].encode('ascii'), -1)
    assert [m.param_id for m in g.values()] == [PARAM[flavour]]     # its own: answered


def test_param_set_changes_what_it_flies(ground_factory):
    g = ground_factory('px4', 1.0)
    g.client.mav.param_set_send(1, 1, b'COM_OF_LOSS_T', 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
    (msg,) = g.values()
    assert msg.param_value == pytest.approx(0.5) and g.ap.offboard_loss_timeout_s == 0.5
    g.client.mav.param_set_send(1, 1, b'COM_OF_LOSS_T', -2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    (msg,) = g.values()                  # refused: the value in force comes back
    assert msg.param_value == pytest.approx(0.5) and g.ap.offboard_loss_timeout_s == 0.5
