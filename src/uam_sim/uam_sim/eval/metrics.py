"""The paper's table metrics of a run (DESIGN §12): RMSE and STD over the sliding window.

Columns: ``x, y, z`` = camera position minus the position that ``q*`` implies
(``p* = p_tag - R_v q*``), cm; ``qx, qy`` = measured image moments minus ``q*``, cm;
``fez`` = contact force along z_v minus ``h*_z`` (the true, noise-free force), N.
Window: the sliding phase after its first ``skip_s`` (2 s), to its end: ``WINDOWS['steady']``,
the paper's steady state; ``WINDOWS['sliding']`` (skip 0) is the whole slide.
"""

from dataclasses import dataclass
import json
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from uam_common.modes import Mode

COLUMNS = ('x_cm', 'y_cm', 'z_cm', 'qx_cm', 'qy_cm', 'fez_n')
WINDOWS = {'steady': 2.0, 'sliding': 0.0}      # the window's skip after SLIDING entry, s
WINDOW_TEXT = {'steady': "the sliding phase after its first 2 s (the paper's steady state)",
               'sliding': 'the whole sliding phase'}
LABELS = {'x_cm': 'x cm', 'y_cm': 'y cm', 'z_cm': 'z cm', 'qx_cm': 'qx cm', 'qy_cm': 'qy cm',
          'fez_n': 'fez N'}

# DESIGN §12, Table II (proposed) and Table III (time-varying, RMSE), for the comparison.
PAPER_TABLE_II = {
    'time_varying': {'x_cm': (1.1355, 1.0011), 'y_cm': (1.7313, 0.8964),
                     'z_cm': (0.2817, 0.2406), 'qx_cm': (1.2392, 1.0476),
                     'qy_cm': (1.1604, 0.6422), 'fez_n': (0.3571, 0.2482)},
    'constant': {'x_cm': (0.9301, 0.8941), 'y_cm': (0.9321, 0.8760), 'z_cm': (0.2627, 0.2311),
                 'qx_cm': (1.0421, 0.9218), 'qy_cm': (1.0233, 0.9038),
                 'fez_n': (0.2031, 0.1921)},
    'random': {'x_cm': (2.3214, 2.073), 'y_cm': (2.5102, 2.214), 'z_cm': (0.4417, 0.3787),
               'qx_cm': (2.4316, 2.2217), 'qy_cm': (2.5192, 2.4121),
               'fez_n': (0.3179, 0.2926)},
}
PAPER_TABLE_III = {
    'ref23': {'x_cm': 2.7021, 'y_cm': 2.2349, 'z_cm': 0.4559, 'qx_cm': 2.3840,
              'qy_cm': 2.5025, 'fez_n': 0.5619},
    'ref25': {'x_cm': 1.2275, 'y_cm': 1.8551, 'z_cm': 0.2921, 'qx_cm': 1.2804,
              'qy_cm': 1.2716, 'fez_n': 0.5173},
}


class MetricsError(ValueError):
    """The run has no usable steady-state window (e.g. it never reached SLIDING)."""


@dataclass(frozen=True)
class Series:
    """The time series the metrics need, from a headless log or a bag.

    Shapes: ``t_s`` (N,), ``mode`` (N,) str, ``p_cam_w``/``q_meas``/``q_star`` (N, 3),
    ``h_z`` (N,) N; ``p_tag_w`` (3,), ``r_v`` (3, 3), ``h_star_z`` N.
    """

    t_s: np.ndarray
    mode: np.ndarray
    p_cam_w: np.ndarray
    q_meas: np.ndarray
    q_star: np.ndarray
    h_z: np.ndarray
    p_tag_w: np.ndarray
    r_v: np.ndarray
    h_star_z: float


def sliding_window(t_s: np.ndarray, mode: np.ndarray, skip_s: float = 2.0,
                   end_trim_s: float = 0.0) -> Tuple[float, float]:
    """Return ``(t0, t1)``: the first SLIDING phase after its first ``skip_s``.

    ``end_trim_s`` ends the window that much before the last SLIDING sample: in a bag the
    mode topic carries no stamp (its receive time is used), so the last samples of the
    phase may already hold the next mode's reference.

    Raises:
        MetricsError: if the run never slid for longer than ``skip_s``.
    """
    sl = np.flatnonzero(np.asarray(mode) == Mode.SLIDING)
    if len(sl) == 0:
        raise MetricsError('the run never reached SLIDING')
    start = sl[0]
    end = start
    while end + 1 < len(mode) and mode[end + 1] == Mode.SLIDING:
        end += 1
    t0, t1 = float(t_s[start]) + skip_s, float(t_s[end]) - end_trim_s
    if t1 <= t0:
        raise MetricsError(f'SLIDING lasted {t1 - t0 + skip_s:.2f} s, not more than {skip_s} s')
    return t0, t1


def _rmse_std(x: np.ndarray) -> Dict[str, float]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {'rmse': float('nan'), 'std': float('nan')}
    return {'rmse': float(np.sqrt(np.mean(x ** 2))), 'std': float(np.std(x))}


def compute_metrics(s: Series, skip_s: float = 2.0, end_trim_s: float = 0.0
                    ) -> Dict[str, object]:
    """Return ``{column: {'rmse', 'std'}, 'window_s': [t0, t1]}`` (see the module doc)."""
    t0, t1 = sliding_window(s.t_s, s.mode, skip_s, end_trim_s)
    w = (s.t_s >= t0) & (s.t_s <= t1)
    p_star = s.p_tag_w[None, :] - s.q_star[w] @ s.r_v.T
    ep = (s.p_cam_w[w] - p_star) * 100.0
    eq = (s.q_meas[w] - s.q_star[w]) * 100.0
    out: Dict[str, object] = {
        'x_cm': _rmse_std(ep[:, 0]), 'y_cm': _rmse_std(ep[:, 1]), 'z_cm': _rmse_std(ep[:, 2]),
        'qx_cm': _rmse_std(eq[:, 0]), 'qy_cm': _rmse_std(eq[:, 1]),
        'fez_n': _rmse_std(s.h_z[w] - s.h_star_z),
        'window_s': [t0, t1],
    }
    return out


def mean_metrics(runs: Sequence[Mapping[str, object]]) -> Dict[str, object]:
    """Return the mean over runs of every column's RMSE and STD (windows: the first run's)."""
    out: Dict[str, object] = {}
    for c in COLUMNS:
        out[c] = {k: float(np.mean([r[c][k] for r in runs])) for k in ('rmse', 'std')}
    out['window_s'] = list(runs[0]['window_s'])
    out['seeds'] = len(runs)
    return out


def format_table(rows: List[Tuple[str, Mapping[str, object]]], paper: Optional[Mapping] = None,
                 title: str = '') -> str:
    """Return a text table, one row per ``(label, metrics)``, ``RMSE / STD`` per column."""
    head = f'| {"run":<26} | ' + ' | '.join(f'{LABELS[c]:>15}' for c in COLUMNS) + ' |'
    sep = '|' + '-' * 28 + '|' + '|'.join('-' * 17 for _ in COLUMNS) + '|'
    lines = [title] if title else []
    lines += [head, sep]
    for label, m in rows:
        cells = [f'{m[c]["rmse"]:7.4f}/{m[c]["std"]:7.4f}' for c in COLUMNS]
        lines.append(f'| {label:<26} | ' + ' | '.join(f'{x:>15}' for x in cells) + ' |')
    if paper is not None:
        cells = [f'{paper[c][0]:7.4f}/{paper[c][1]:7.4f}' for c in COLUMNS]
        lines.append(f'| {"paper Table II":<26} | ' + ' | '.join(f'{x:>15}' for x in cells)
                     + ' |')
    return '\n'.join(lines)


def to_json(metrics: Mapping[str, object], modes: Sequence[Tuple[float, str, str]],
            seeds: int) -> str:
    """Return the ``--json`` document of the issue (means over seeds when ``seeds > 1``)."""
    doc = {c: metrics[c] for c in COLUMNS}
    doc['window_s'] = list(metrics['window_s'])
    doc['modes'] = [[float(t), m, r] for t, m, r in modes]
    doc['seeds'] = int(seeds)
    return json.dumps(doc, indent=2)
