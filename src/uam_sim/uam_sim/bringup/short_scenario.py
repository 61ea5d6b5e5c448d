"""The short ``paper_sim`` that the graph tests and benchmarks fly (one definition).

``paper_sim`` with a 5 cm stand-off, the start 4 cm from it (3, -2, 3 cm off the
stand-off position) and a 4 s slide: a whole flight through the bridge, start-up to DONE,
in well under a minute. :func:`short_paper_sim` returns the scenario as a mapping (the
YAML of ``paper_sim`` with those keys changed), :func:`write_short_paper_sim` writes it
for ``uam-graph --scenario PATH``.

The 5 cm stand-off shortens the approach; it is closer to the blade than a link loss
allows: for the autopilot's offboard-loss time (PX4 ``COM_OF_LOSS_T``) the vehicle flies
the last setpoint it got, and with PX4's default 1 s 6 of 12 link-stall flights half a
second into POSITIONING touched the blade, at up to 10.9 N (docs/safety.md rule 16). A
test of a fault in POSITIONING flies ``standoff_m=None``: paper_sim's own (0.15 m, as
config/hybrid_controller.yaml ships).
"""

import pathlib
from typing import Any, Dict, Optional, Union

import numpy as np
from uam_sim.world.scenario import load_scenario, resolve_scenario_path
import yaml

SHORT_NAME = 'paper_sim_short'
SHORT_DURATION_S = 30.0         # the scenario's duration_s (uam-graph's default --duration)
STANDOFF_M = 0.05
SLIDE_S = 4.0
# the stand-off moments q* = [x, y, z]: z = paper_sim's contact depth 0.35 m plus the stand-off
Q_STANDOFF = (-0.1, 0.0, 0.35 + STANDOFF_M)
START_OFFSET_M = (0.03, -0.02, 0.03)     # the start, from the stand-off position in W


def short_paper_sim(name: str = SHORT_NAME, duration_s: Optional[float] = SHORT_DURATION_S,
                    standoff_m: Optional[float] = STANDOFF_M) -> Dict[str, Any]:
    """Return the short paper_sim as a scenario mapping (as loaded from YAML).

    Args:
        name: the scenario's ``name``.
        duration_s: its ``duration_s``; None keeps paper_sim's.
        standoff_m: the stand-off, m (None: paper_sim's own); the start stays
            ``START_OFFSET_M`` from the stand-off position.
    """
    with open(resolve_scenario_path('paper_sim'), 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    if standoff_m is None:
        standoff_m = data['mission']['standoff_m']
    depth = float(data['mission']['contact_depth_m'])
    q_standoff = (Q_STANDOFF[0], Q_STANDOFF[1], depth + float(standoff_m))
    p_stand = load_scenario('paper_sim').p_star_w(np.array(q_standoff))
    data['name'] = name
    data['mission']['standoff_m'] = float(standoff_m)
    data['start']['p0_w'] = [float(x) for x in p_stand + np.array(START_OFFSET_M)]
    data['mission']['trajectory']['duration_s'] = SLIDE_S
    if duration_s is not None:
        data['duration_s'] = duration_s
    return data


def write_short_paper_sim(folder: Union[str, pathlib.Path], name: str = SHORT_NAME,
                          duration_s: Optional[float] = SHORT_DURATION_S,
                          standoff_m: Optional[float] = STANDOFF_M) -> pathlib.Path:
    """Write :func:`short_paper_sim` to ``folder/<name>.yaml``; return the path."""
    path = pathlib.Path(folder) / f'{name}.yaml'
    path.write_text(yaml.safe_dump(short_paper_sim(name, duration_s, standoff_m)))
    return path
