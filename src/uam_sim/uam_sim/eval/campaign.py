"""Campaigns of headless runs: where they run (serial, processes, dask) and Monte-Carlo draws.

``map_runs(fn, items, scheduler, jobs)`` returns ``[fn(item) for item in items]`` in order:

- ``scheduler = ''``: serially, or with ``jobs > 1`` in a local process pool;
- ``'local'``: on a ``dask.distributed.LocalCluster`` of ``jobs`` single-threaded worker
  processes, started and closed here;
- any other text: the address of a running dask scheduler (``tcp://host:8786``), a lab's
  cluster whose workers have this project installed.

Every run is a pure function of its item (scenario name, options, seed): where it runs does
not change its result, so the metrics of a dask campaign are those of the serial run for the
same seeds (``test/test_campaign.py`` checks the arrays bit for bit).

Monte-Carlo (``uam-eval --campaign N``): run ``i`` draws the realism terms from
``CAMPAIGN_RANGES`` (uniform, seeded by ``SeedSequence([seed, i, 19])``) on top of the
scenario, and flies seed ``seed + i``. ``summarise`` reports each column's median and 95th
percentile over the runs that slid, and the share of runs that never slid and of those that
handed the vehicle over to the autopilot (HANDOVER) - the envelope to know before flying.
"""

from concurrent.futures import ProcessPoolExecutor
import dataclasses
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from .metrics import COLUMNS

# The realism terms a campaign draws, uniform in [lo, hi] (DESIGN §11 names them; the ranges
# bracket the scenario defaults: +8 % mass, -5 % hover thrust, 0.5 deg bias and mounting,
# 0.1 N sensor noise).
CAMPAIGN_RANGES: Dict[str, Tuple[float, float]] = {
    'mass_error': (0.0, 0.15),               # plant mass = (1 + e) x the model's
    'hover_thrust_error': (-0.10, 0.0),      # thrust at the configured hover command
    'attitude_bias_deg': (0.0, 1.0),         # the autopilot's roll/pitch estimate bias
    'camera_mount_error_deg': (0.0, 1.0),    # the camera's mounting, unknown to the model
    'sensor_noise_n': (0.1, 0.2),            # force-sensor noise per axis (plant), N
}
PLANT_TERMS = ('sensor_noise_n',)


class CampaignError(ValueError):
    """A bad scheduler or campaign setting; the message says which and why."""


def draw_terms(seed: int, index: int) -> Dict[str, float]:
    """Return run ``index``'s realism terms, drawn from ``CAMPAIGN_RANGES``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 19]))
    return {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in CAMPAIGN_RANGES.items()}


def apply_terms(scn: Any, terms: Optional[Mapping[str, float]]) -> Any:
    """Return the scenario with the drawn terms (realism, and the plant's sensor noise)."""
    if not terms:
        return scn
    realism = {k: v for k, v in terms.items() if k not in PLANT_TERMS}
    plant = {k: v for k, v in terms.items() if k in PLANT_TERMS}
    return dataclasses.replace(scn, realism=dataclasses.replace(scn.realism, **realism),
                               plant=dataclasses.replace(scn.plant, **plant))


def map_runs(fn: Callable[[Any], Any], items: Sequence[Any], scheduler: str = '',
             jobs: int = 1) -> List[Any]:
    """Return ``[fn(item) for item in items]``, run where ``scheduler`` says (module doc).

    Raises:
        CampaignError: dask is not installed, or the scheduler cannot be reached.
    """
    items = list(items)
    if not scheduler:
        if jobs > 1 and len(items) > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                return list(pool.map(fn, items))
        return [fn(item) for item in items]
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise CampaignError('--scheduler needs dask.distributed (pip install '
                            "'distributed' as pinned in requirements.txt)") from None
    cluster = None
    try:
        if scheduler == 'local':
            cluster = LocalCluster(n_workers=max(1, int(jobs)), threads_per_worker=1,
                                   processes=True, dashboard_address=':0')
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout='10s')
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise CampaignError(f'--scheduler {scheduler}: {exc}') from None
    try:
        futures = client.map(fn, items, pure=False)
        return client.gather(futures)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def summarise(results: Sequence[Tuple[Optional[Mapping[str, Any]], bool]]
              ) -> Dict[str, Any]:
    """Return the campaign's envelope from ``(metrics or None, handed_over)`` per run.

    ``{'runs', 'never_slid', 'handed_over', column: {'median', 'p95'} of the RMSE}``;
    the shares are fractions of all runs, the columns over the runs that slid.
    """
    n = len(results)
    slid = [m for m, _ in results if m is not None]
    out: Dict[str, Any] = {'runs': n, 'slid': len(slid),
                           'never_slid': (n - len(slid)) / n if n else 0.0,
                           'handed_over': sum(1 for _, h in results if h) / n if n else 0.0}
    for c in COLUMNS:
        vals = np.asarray([m[c]['rmse'] for m in slid], dtype=float)
        out[c] = ({'median': float(np.median(vals)), 'p95': float(np.percentile(vals, 95))}
                  if len(vals) else {'median': float('nan'), 'p95': float('nan')})
    return out


def format_summary(s: Mapping[str, Any], title: str = '') -> str:
    """Return the envelope as text: one row of medians, one of 95th percentiles."""
    head = '| statistic | ' + ' | '.join(COLUMNS) + ' |'
    lines = [title] if title else []
    lines += [head, '|---|' + '---|' * len(COLUMNS)]
    for stat in ('median', 'p95'):
        lines.append(f'| RMSE {stat} | ' + ' | '.join(f'{s[c][stat]:.4f}' for c in COLUMNS)
                     + ' |')
    lines.append(f'runs {s["runs"]}: slid {s["slid"]}, never slid {100 * s["never_slid"]:.0f} %, '
                 f'handed over {100 * s["handed_over"]:.0f} %')
    return '\n'.join(lines)
