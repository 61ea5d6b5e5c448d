"""The vehicle's bag of a flight over the ground link, judged as issue 16 asks (pure, no rclpy).

``link_figures(vehicle_bag, ground_bag, scenario)`` reads the bags written by
``uam_sim.bringup.ground_trial.fly_over_link`` and returns ``LinkFigures``:

- ``fez_rmse_n``: fez of the vehicle's bag, as ``uam-eval --bag`` computes it (the sliding
  window after its first 2 s, ``BAG_END_TRIM_S`` before its end);
- ``cmd_p50_ms`` / ``cmd_p99_ms``: the image stamp -> ``cmd/force`` latency of the vehicle's
  bag (``bag_eval.stage_latencies``: receive time in the vehicle's recorder minus the image
  stamp the controller copies; the figure ``uam-eval --bag`` prints);
- ``gaps``: per ``cmd/force`` and ``image_moments``, ``frame_gaps`` over the flight;
- ``vehicle_counts`` / ``ground_counts``: messages per topic in each bag;
- with windows (when the link was cut or limited, wall-clock seconds as the image stamps):
  ``window_p99_ms`` and ``rest_p99_ms``, the same latency for the images stamped inside
  them (and up to ``after_s`` after each: 3 s for a cut) and for the rest of the same
  flight (``split_latency``), so that the link's share is told from the machine's load:
  both halves share the load of the same minute, while two flights do not;
- with windows, the judged figure (``block_quantiles``): the flight cut into blocks of
  ``BLOCK_S`` at the windows' edges, per block the ``BLOCK_QUANTILE``-th percentile of its
  latencies, and the median of those over the blocks inside the windows
  (``window_block_ms``) against the median over the blocks around them, within
  ``CONTROL_REACH_S`` (``rest_block_ms``). A link that slows the loop slows it in every
  block it touches; a burst of the machine's other jobs lifts one block or two, which a
  pooled p99 (a handful of commands) follows but a median of blocks does not.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Set, Tuple

import numpy as np

from uam_bag.errors import BagError
from uam_bag.reader import bag_info, read_raw

from .bag_eval import _header_stamp_ns, bag_arrays, series_from_arrays, stage_latencies
from .eval_cli import BAG_END_TRIM_S
from .metrics import compute_metrics

GAP_TOPICS = ('/cmd/force', '/image_moments')
FRAME_TOPIC = '/camera/camera_info'
WINDOW_AFTER_S = 3.0          # the window runs on this long after the link came back
BLOCK_S = 2.0                 # block_quantiles: the length of a block
BLOCK_QUANTILE = 95.0         # ... the percentile of each block's latencies
BLOCK_MIN_COUNT = 20          # ... a block with fewer commands is left out
CONTROL_REACH_S = 6.0         # ... the blocks around the windows: this far from them


@dataclass
class LinkFigures:
    """The vehicle-side figures of one flight (see the module docstring)."""

    fez_rmse_n: float
    cmd_p50_ms: float
    cmd_p99_ms: float
    cmd_count: int
    gaps: Dict[str, Dict[str, float]]
    vehicle_counts: Dict[str, int]
    ground_counts: Dict[str, int]
    window_p99_ms: Optional[float] = None
    rest_p99_ms: Optional[float] = None
    window_count: int = 0
    rest_count: int = 0
    window_block_ms: Optional[float] = None
    rest_block_ms: Optional[float] = None
    window_blocks: int = 0
    rest_blocks: int = 0
    notes: List[str] = field(default_factory=list)

    def line(self) -> str:
        """Return the figures on one line, for people."""
        gaps = ', '.join(f'{t.lstrip("/")} {g["missing"]}/{g["frames"]} missed, run '
                         f'{g["run"]}, stamp gap {g["stamp_gap_s"]:.3f} s, rx gap '
                         f'{g["rx_gap_s"]:.3f} s' for t, g in sorted(self.gaps.items()))
        camera = max((g['camera_gap_s'] for g in self.gaps.values()), default=0.0)

        def pair(topic: str) -> str:
            return f'{self.ground_counts.get(topic, 0)}/{self.vehicle_counts.get(topic, 0)}'
        return (f'fez {self.fez_rmse_n:.3f} N  image->cmd/force p50 {self.cmd_p50_ms:.1f} '
                f'p99 {self.cmd_p99_ms:.1f} ms (n {self.cmd_count})  vehicle bag: {gaps} '
                f'(camera gap {camera:.3f} s)  ground/vehicle msgs: image '
                f'{pair("/camera/image_raw")}, cmd/force {pair("/cmd/force")}, fcu/state '
                f'{pair("/fcu/state")}'
                + ('' if self.window_p99_ms is None else
                   f'  p99 in the link windows {self.window_p99_ms:.1f} ms (n '
                   f'{self.window_count}), rest {self.rest_p99_ms:.1f} ms (n {self.rest_count})')
                + ('' if self.window_block_ms is None else
                   f'; median of the p{BLOCK_QUANTILE:g} of {BLOCK_S:g} s blocks in the windows '
                   f'{self.window_block_ms:.1f} ms ({self.window_blocks} blocks), around them '
                   f'{self.rest_block_ms:.1f} ms ({self.rest_blocks})'))


def frame_gaps(bag: str, topics: Sequence[str] = GAP_TOPICS) -> Dict[str, Dict[str, float]]:
    """Return, per topic, the gaps of a vehicle's bag over its flight (first..last cmd/force).

    The camera's frames are the ``camera/camera_info`` stamps (one per image, the stamp every
    stage copies; ``benchmarks/bench_graph.py`` counts drops the same way). Per topic:
    ``frames`` in the flight, ``missing`` frames without a message of that stamp, ``run``
    the longest run of consecutive frames without one, ``stamp_gap_s`` the largest gap
    between its stamps, ``rx_gap_s`` the largest gap between its receive times, and
    ``camera_gap_s`` the largest gap between the frames themselves (the camera's own).

    Raises:
        BagError: for an unreadable bag, or one without cmd/force or camera_info.
    """
    wanted = sorted({FRAME_TOPIC, '/cmd/force', *topics})
    stamps: Dict[str, Set[int]] = {t: set() for t in wanted}
    rx: Dict[str, List[Tuple[int, int]]] = {t: [] for t in wanted}   # (stamp, receive)
    for rec in read_raw(bag, wanted):
        stamp = _header_stamp_ns(rec.data)
        stamps[rec.topic].add(stamp)
        rx[rec.topic].append((stamp, rec.t_ns))
    if not stamps['/cmd/force'] or not stamps[FRAME_TOPIC]:
        raise BagError(bag, 'no cmd/force or camera/camera_info recorded: no flight to judge')
    lo, hi = min(stamps['/cmd/force']), max(stamps['/cmd/force'])
    frames = sorted(s for s in stamps[FRAME_TOPIC] if lo <= s <= hi)

    def largest(values: Sequence[int]) -> float:
        values = sorted(values)
        return max((b - a for a, b in zip(values, values[1:])), default=0) * 1e-9

    out = {}
    for topic in topics:
        run = longest = missing = 0
        for frame in frames:
            if frame in stamps[topic]:
                run = 0
                continue
            missing += 1
            run += 1
            longest = max(longest, run)
        out[topic] = {
            'frames': len(frames), 'missing': missing, 'run': longest,
            'stamp_gap_s': largest([s for s in stamps[topic] if lo <= s <= hi]),
            'rx_gap_s': largest([t for s, t in rx[topic] if lo <= s <= hi]),
            'camera_gap_s': largest(frames)}
    return out


def cmd_latencies(bag: str) -> Tuple[np.ndarray, np.ndarray]:
    """Return (image stamps s, image stamp -> first ``cmd/force`` arrival ms) of a bag."""
    first: Dict[int, int] = {}
    for rec in read_raw(bag, ['/cmd/force']):
        stamp = _header_stamp_ns(rec.data)
        if stamp not in first or rec.t_ns < first[stamp]:
            first[stamp] = rec.t_ns
    stamps = np.array(sorted(first), dtype=np.int64)
    lat = np.array([first[s] - s for s in stamps], dtype=float) * 1e-6
    return stamps * 1e-9, lat


def split_latency(stamps_s: np.ndarray, lat_ms: np.ndarray,
                  windows: Sequence[Tuple[float, float]],
                  after_s: float = WINDOW_AFTER_S) -> Tuple[np.ndarray, np.ndarray]:
    """Return (latencies of the images stamped inside ``windows``, those of the rest), ms.

    Args:
        stamps_s, lat_ms: ``cmd_latencies`` of one bag (image stamps s, latencies ms).
        windows: (start, end) wall-clock s, as the stamps; each extended by ``after_s``.
        after_s: how long a window's effect may last after its end (>= 0), s.
    """
    inside = np.zeros(stamps_s.shape, dtype=bool)
    for start, end in windows:
        inside |= (stamps_s >= start) & (stamps_s <= end + after_s)
    return lat_ms[inside], lat_ms[~inside]


def block_quantiles(stamps_s: np.ndarray, lat_ms: np.ndarray,
                    windows: Sequence[Tuple[float, float]], after_s: float = WINDOW_AFTER_S,
                    block_s: float = BLOCK_S, quantile: float = BLOCK_QUANTILE,
                    reach_s: float = CONTROL_REACH_S,
                    min_count: int = BLOCK_MIN_COUNT) -> Tuple[np.ndarray, np.ndarray]:
    """Return the ``quantile``-th percentile latency of each block inside / around windows, ms.

    The images from ``reach_s`` before the first window to ``reach_s`` after the last one
    (each window extended by ``after_s``) are cut at the windows' edges, each piece into
    blocks of about ``block_s``; a block with fewer than ``min_count`` images is left out,
    a block whose middle lies in a window is inside.

    Args:
        stamps_s, lat_ms: ``cmd_latencies`` of one bag (image stamps s, latencies ms).
        windows: (start, end) wall-clock s, as the stamps (at least one).
    """
    spans = [(start, end + after_s) for start, end in windows]
    lo = max(stamps_s[0], min(a for a, _ in spans) - reach_s)
    hi = min(stamps_s[-1], max(b for _, b in spans) + reach_s) + 1e-9
    edges = sorted({lo, hi} | {e for span in spans for e in span if lo < e < hi})
    inside, around = [], []
    for a, b in zip(edges, edges[1:]):
        cuts = np.linspace(a, b, max(1, int(round((b - a) / block_s))) + 1)
        for c, d in zip(cuts, cuts[1:]):
            sel = (stamps_s >= c) & (stamps_s < d)
            if sel.sum() < min_count:
                continue
            mid = 0.5 * (c + d)
            (inside if any(s <= mid <= e for s, e in spans) else around).append(
                float(np.percentile(lat_ms[sel], quantile)))
    return np.array(inside), np.array(around)


def topic_counts(bag: str, notes: List[str]) -> Dict[str, int]:
    """Return the messages per topic of ``bag`` ({} and a note when it cannot be read)."""
    try:
        return {t.name: int(t.count) for t in bag_info(bag).topics}
    except BagError as err:   # e.g. a ground bag the recorder could not finish
        notes.append(str(err))
        return {}


def link_figures(vehicle_bag: str, ground_bag: str, scenario,
                 windows: Optional[Sequence[Tuple[float, float]]] = None,
                 after_s: float = WINDOW_AFTER_S) -> LinkFigures:
    """Return the figures of one flight over the link (see the module docstring).

    Args:
        vehicle_bag, ground_bag: the two bags of the flight.
        scenario: the flown ``uam_sim.world.scenario.Scenario``.
        windows: when the link was cut or limited, (start, end) in wall-clock s (the
            trial's ``TrialResult.link_windows``), or None.
        after_s: each window extended by this much (``split_latency``), s.

    Raises:
        BagError: for an unreadable vehicle bag; MetricsError: when it never slid.
    """
    arrays, _ = bag_arrays(vehicle_bag, scenario)
    metrics = compute_metrics(series_from_arrays(arrays, scenario), end_trim_s=BAG_END_TRIM_S)
    cmd = next(st for st in stage_latencies(vehicle_bag).stages if st.topic == '/cmd/force')
    notes: List[str] = []
    fig = LinkFigures(
        fez_rmse_n=float(metrics['fez_n']['rmse']), cmd_p50_ms=cmd.p50_ms,
        cmd_p99_ms=cmd.p99_ms, cmd_count=cmd.count, gaps=frame_gaps(vehicle_bag),
        vehicle_counts=topic_counts(vehicle_bag, notes),
        ground_counts=topic_counts(ground_bag, notes), notes=notes)
    if windows:
        stamps, lat = cmd_latencies(vehicle_bag)
        inside, around = block_quantiles(stamps, lat, windows, after_s)
        fig.window_blocks, fig.rest_blocks = int(inside.size), int(around.size)
        if inside.size and around.size:
            fig.window_block_ms = float(np.median(inside))
            fig.rest_block_ms = float(np.median(around))
        inside, rest = split_latency(stamps, lat, windows, after_s)
        fig.window_count, fig.rest_count = int(inside.size), int(rest.size)
        if inside.size and rest.size:
            fig.window_p99_ms = float(np.percentile(inside, 99))
            fig.rest_p99_ms = float(np.percentile(rest, 99))
        else:
            notes.append('no cmd/force stamped inside (or outside) the link windows')
    return fig
