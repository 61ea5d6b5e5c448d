"""A recorded flight (rosbag2) -> the arrays of the metrics and the plots (pure, no rclpy).

Reads ``ground_truth/odom`` (camera position = body pose + camera offset), ``image_moments``
(q as the perception saw it), ``controller/error`` (e = q - q*, so q* = q - e),
``contact_wrench`` (force on the UAM in the body frame, turned into ``h = -R_v^T R f``),
``controller/mode``, ``disturbance`` and ``tag/corners``, and samples them all at the stamps
of ``image_moments`` (the last value at or before each stamp). A bag of one vehicle under
a namespace (``/uav1/ground_truth/odom``, ...) is read there (``bag_namespace``).

``stage_latencies`` measures the pipeline of a recorded run: for each stage
(``camera/image_raw``, ``tag/corners``, ``image_moments``, ``disturbance``, ``cmd/force``)
the latency from the image stamp to the message's arrival in the bag (its receive time
minus its header stamp, which every stage copies from the image), and the images for
which no corners arrived.
"""

import bisect
from dataclasses import dataclass
import struct
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from uam_bag.reader import bag_info, read_bag, read_raw
from uam_common.geometry import quat_to_rot
from uam_common.modes import Mode
from uam_sim.world.scenario import Scenario

from .metrics import MetricsError, Series


TOPICS = ('/ground_truth/odom', '/image_moments', '/controller/error', '/contact_wrench',
          '/controller/mode', '/disturbance', '/tag/corners')
REQUIRED = ('/ground_truth/odom', '/image_moments')


def _stamp(msg) -> float:
    st = msg.header.stamp
    return float(st.sec) + 1e-9 * float(st.nanosec)


def _v3(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


class _Track:
    """Samples of one topic, looked up by 'last at or before t'."""

    def __init__(self) -> None:
        self.t: List[float] = []
        self.v: List[object] = []

    def add(self, t: float, v: object) -> None:
        if self.t and t < self.t[-1]:
            i = bisect.bisect_right(self.t, t)
            self.t.insert(i, t)
            self.v.insert(i, v)
        else:
            self.t.append(t)
            self.v.append(v)

    def at(self, t: float, default=None):
        i = bisect.bisect_right(self.t, t + 1e-9) - 1
        return self.v[i] if i >= 0 else default


def bag_namespace(present: Iterable[str]) -> str:
    """Return the namespace of the one vehicle a bag holds ('' or e.g. ``/uav1``).

    A bag of ``uam-graph --namespace uav1`` (or of one vehicle of ``--vehicles``) has its
    topics under ``/uav1``; the evaluation then reads them there. '' when the bag has the
    root's ``/ground_truth/odom`` or no single namespaced one.
    """
    present = set(present)
    if REQUIRED[0] in present:
        return ''
    found = [t[:-len(REQUIRED[0])] for t in present if t.endswith(REQUIRED[0])]
    return found[0] if len(found) == 1 else ''


def _in_namespace(present: Iterable[str], ns: str) -> set:
    """Return the topics of ``present`` under ``ns``, with ``ns`` taken off."""
    return {t[len(ns):] for t in present if t.startswith(ns + '/')} if ns else set(present)


def bag_arrays(path: str, scn: Scenario) -> Tuple[Dict[str, np.ndarray], List[Tuple]]:
    """Return ``(arrays, transitions)`` of a recorded run (see the module doc).

    Raises:
        BagError: for a missing or unreadable bag.
        MetricsError: if the bag lacks ``image_moments`` or ``ground_truth/odom``.
    """
    tr = {t: _Track() for t in TOPICS}
    transitions: List[Tuple[float, str, str]] = []
    present = {s.name for s in bag_info(path).topics}
    ns = bag_namespace(present)
    present = _in_namespace(present, ns)
    missing = [t for t in REQUIRED if t not in present]
    if missing:
        raise MetricsError(f'{path}: the bag needs {" and ".join(missing)} to be evaluated '
                           f'(it has {", ".join(sorted(present)) or "no topics"})')
    for topic, t_ns, _, msg in read_bag(path, [ns + t for t in TOPICS if t in present]):
        topic = topic[len(ns):]
        if topic == '/controller/mode':
            text = str(msg.data)
            mode, _, reason = text.partition(': ')
            t = t_ns * 1e-9
            tr[topic].add(t, mode.strip())
            transitions.append((t, mode.strip(), reason))
            continue
        t = _stamp(msg)
        if topic == '/ground_truth/odom':
            p = msg.pose.pose.position
            o = msg.pose.pose.orientation
            tr[topic].add(t, (np.array([p.x, p.y, p.z]), quat_to_rot([o.w, o.x, o.y, o.z])))
        elif topic == '/contact_wrench':
            tr[topic].add(t, _v3(msg.wrench.force))
        elif topic == '/tag/corners':
            pts = np.array([[p.x, p.y] for p in msg.polygon.points], dtype=float)
            if pts.shape == (4, 2):
                tr[topic].add(t, pts)
        else:
            tr[topic].add(t, _v3(msg.vector))
    if not tr['/image_moments'].t or not tr['/ground_truth/odom'].t:
        raise MetricsError(f'{path}: the bag needs image_moments and ground_truth/odom '
                           'to be evaluated')
    r_v = scn.R_v
    cam_b = np.asarray(scn.plant.camera_offset_b)
    tool_b = np.asarray(scn.plant.tool_offset_b)
    h_star = np.asarray(scn.controller.get('h_star', [0.0, 0.0, 0.0]), dtype=float)
    keys = ('t_s', 'mode', 'p_cam_w', 'tool_w', 'q_meas', 'q_star', 'h_true', 'd_hat_w',
            'corners_px')
    out: Dict[str, list] = {k: [] for k in keys}
    nan3 = np.full(3, np.nan)
    for t, q in zip(tr['/image_moments'].t, tr['/image_moments'].v):
        odom = tr['/ground_truth/odom'].at(t)
        if odom is None:
            continue
        p, rot = odom
        e = tr['/controller/error'].at(t)
        f_b = tr['/contact_wrench'].at(t)
        mode = tr['/controller/mode'].at(t, Mode.IDLE)
        out['t_s'].append(t)
        out['mode'].append(mode)
        out['p_cam_w'].append(p + rot @ cam_b)
        out['tool_w'].append(p + rot @ tool_b)
        out['q_meas'].append(q)
        out['q_star'].append(q - e if e is not None else nan3)
        out['h_true'].append(-r_v.T @ (rot @ f_b) if f_b is not None else nan3)
        d = tr['/disturbance'].at(t)
        out['d_hat_w'].append(d if d is not None else nan3)
        c = tr['/tag/corners'].at(t)
        out['corners_px'].append(c if c is not None else np.full((4, 2), np.nan))
    arrays = {k: np.asarray(v, dtype=float if k != 'mode' else object)
              for k, v in out.items()}
    arrays['mode'] = np.asarray(out['mode'], dtype=str)
    t0 = arrays['t_s'][0]
    arrays['t_s'] = arrays['t_s'] - t0
    transitions = [(t - t0, m, r) for t, m, r in transitions]
    arrays['h_star'] = h_star
    return arrays, transitions


def series_from_arrays(a: Dict[str, np.ndarray], scn: Scenario,
                       h_star_z: Optional[float] = None) -> Series:
    """Return the metrics ``Series`` of a log's or a bag's arrays."""
    hz = a['h_z'] if 'h_z' in a else a['h_true'][:, 2]
    if h_star_z is None:
        h_star_z = float(np.asarray(scn.controller.get('h_star', [0, 0, 0]))[2])
    return Series(t_s=a['t_s'], mode=a['mode'], p_cam_w=a['p_cam_w'], q_meas=a['q_meas'],
                  q_star=a['q_star'], h_z=hz, p_tag_w=np.asarray(scn.tag_center_w),
                  r_v=scn.R_v, h_star_z=h_star_z)


IMAGE_TOPIC = '/camera/image_raw'
LATENCY_STAGES = (IMAGE_TOPIC, '/tag/corners', '/image_moments', '/disturbance', '/cmd/force')


@dataclass(frozen=True)
class StageLatency:
    """The latency of one stage: ``count`` messages, percentiles in ms (NaN without any)."""

    topic: str
    count: int
    p50_ms: float
    p99_ms: float
    max_ms: float


@dataclass(frozen=True)
class LatencyReport:
    """The stages of a run, and the images (None if not recorded) and those without corners."""

    stages: Tuple[StageLatency, ...]
    images: Optional[int]
    images_without_corners: Optional[int]


def _header_stamp_ns(data: bytes) -> int:
    """Return ``header.stamp`` in ns of a serialized message that starts with a Header.

    CDR: a 4-byte encapsulation header (byte 1 odd = little endian), then the stamp as
    int32 sec and uint32 nanosec.
    """
    sec, nsec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nsec


def stage_latencies(path: str, stages: Sequence[str] = LATENCY_STAGES) -> LatencyReport:
    """Return the image-stamp-to-bag latency of each stage of a recorded run.

    A stage's message is matched to its image by the header stamp; only the first message
    per stamp counts (the controller repeats the last stamp on commands without a new
    image). With the images in the bag, stamps that are not an image's are left out.

    Raises:
        BagError: for a missing or unreadable bag.
    """
    present = {t.name for t in bag_info(path).topics}
    ns = bag_namespace(present)
    present = _in_namespace(present, ns)
    wanted = [ns + t for t in stages if t in present]
    first: Dict[str, Dict[int, int]] = {t: {} for t in stages}
    for rec in read_raw(path, wanted) if wanted else ():
        arrivals = first[rec.topic[len(ns):]]
        stamp = _header_stamp_ns(rec.data)
        if stamp not in arrivals or rec.t_ns < arrivals[stamp]:
            arrivals[stamp] = rec.t_ns
    images = first.get(IMAGE_TOPIC) if IMAGE_TOPIC in present else None
    rows = []
    for topic in stages:
        lat = np.array([t_ns - stamp for stamp, t_ns in first[topic].items()
                        if images is None or stamp in images], dtype=float) * 1e-6
        if lat.size:
            rows.append(StageLatency(topic, int(lat.size), float(np.percentile(lat, 50)),
                                     float(np.percentile(lat, 99)), float(lat.max())))
        else:
            rows.append(StageLatency(topic, 0, np.nan, np.nan, np.nan))
    without = None
    if images is not None:
        without = sum(1 for stamp in images if stamp not in first.get('/tag/corners', {}))
    return LatencyReport(tuple(rows), None if images is None else len(images), without)


def format_latency(report: LatencyReport) -> str:
    """Return the latency table ``uam-eval --bag`` prints."""
    def ms(v: float) -> str:
        return f'{v:9.1f}' if np.isfinite(v) else f'{"-":>9}'
    lines = ['latency from the image stamp to the arrival in the bag (first message per '
             'image stamp):',
             f'| {"stage":<20} | {"n":>6} | {"p50 ms":>9} | {"p99 ms":>9} | {"max ms":>9} |']
    for st in report.stages:
        lines.append(f'| {st.topic.lstrip("/"):<20} | {st.count:>6} | {ms(st.p50_ms)} | '
                     f'{ms(st.p99_ms)} | {ms(st.max_ms)} |')
    if report.images is None:
        lines.append('images without corners: - (camera/image_raw not recorded)')
    else:
        lines.append(f'images without corners: {report.images_without_corners} of '
                     f'{report.images}')
    return '\n'.join(lines)
