"""The link-silent fault on the DDS stacks in the whole graph: one flight per stack.

``uam-graph --stack px4|mavros --fault link:<bridge>:POSITIONING+0.5:2`` on the short
``paper_sim`` of test_graph.py at the shipped 15 cm stand-off: the sim's stand-in stalls its
link for 2 s (the sim's ``link_silent_s``), the one simulated autopilot flies the last
setpoint for its ``COM_OF_LOSS_T`` (0.5 s, set up for contact work), leaves OFFBOARD for
AUTO.LOITER, the link comes back, and the run must pass the fault matrix's checks (peak
force <= 2 h*, no flyaway, a clean end, no process left).

Not at the graph test's 5 cm: a link stall there is closer to the blade than the blind
second allows (docs/safety.md rule 16: with PX4's default 1 s, 6 of 12 such flights touched
the blade, at up to 10.9 N, and one fresh-clone CI run failed this test at 12.2 N).
"""

import pathlib

import pytest

from uam_sim.bringup.client import GraphProcess, pid_alive
from uam_sim.bringup.faults import judge
from uam_sim.bringup.short_scenario import write_short_paper_sim
from uam_sim.world.scenario import load_scenario

WALL_LIMIT_S = 90.0


@pytest.fixture
def short_scenario(tmp_path) -> pathlib.Path:
    """Return the short paper_sim at paper_sim's own 15 cm stand-off (the start 4 cm off)."""
    return write_short_paper_sim(tmp_path, standoff_m=None)


@pytest.mark.parametrize('stack', ('px4', 'mavros'))
def test_link_silent_on_the_stack_hands_the_vehicle_to_the_autopilot_hold(
        stack, short_scenario, tmp_path):
    h_star = float(load_scenario(str(short_scenario)).controller['h_star'][2])
    logs = tmp_path / 'logs'
    graph = GraphProcess(['--scenario', str(short_scenario), '--isolated', '--duration', '30',
                          '--stack', stack, '--log-dir', str(logs),
                          '--fault', f'link:{stack}_bridge:POSITIONING+0.5:2'])
    try:
        code = graph.wait(WALL_LIMIT_S)
    finally:
        graph.stop()
    out = '\n'.join(graph.lines)
    summary = graph.summary()
    assert code == 0 and summary is not None, out
    fault = summary['faults'][0]
    assert fault['fired'] and fault['stall_ok'] and fault['resume_ok'], (fault, out)
    sim_log = (logs / 'sim.log').read_text(errors='replace')
    assert 'stand-in link stalled for 2 s' in sim_log and 'stand-in link back' in sim_log
    modes = summary['fcu_modes']
    assert 'OFFBOARD' in modes and 'AUTO.LOITER' in modes[modes.index('OFFBOARD'):], modes
    assert summary['handover'], out
    checks = judge(summary, 2.0 * h_star)
    assert checks['ok'], (checks, out)
    assert not [p for p in graph.all_pids() if pid_alive(p)]
