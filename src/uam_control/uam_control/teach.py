"""Teach and repeat: record an image trajectory ``q(t)``, smooth it, replay it as ``q*(t)``.

Task A of the paper (DESIGN §8, §12): a person moves the UAM along the surface while the
image moments ``q`` (m, virtual camera frame V) are recorded; the trajectory is then
smoothed, resampled to the control rate and saved, and the SLIDING mode repeats it as
``q*(t)`` with ``q*_dot`` and ``q*_ddot`` for the feed-forward of (26) and (38).

- ``Teacher``: accumulates ``(t_s, q)`` samples; NaN/inf and out-of-order (or repeated)
  times are rejected and counted, never raised.
- Smoothing: a local polynomial (Savitzky–Golay) least-squares fit over a sliding window of
  ``smoothing_window_s``, evaluated at the resampling grid; zero phase (the window is
  centred), works on the irregular camera timestamps, shrinks to one side at the ends.
  Derivatives come from the same fit (its first and second derivative), never from
  differencing noise.
- ``TaughtTrajectory``: ``duration_s`` and ``sample(t_s) -> (q*, q*_dot, q*_ddot)``, the
  interface of ``uam_control.trajectory``; ``save(path)`` writes YAML (``.yaml``/``.yml``)
  or CSV (``.csv``) with columns ``t, qx, qy, qz`` and metadata ``a_star``, ``z_star``,
  ``source``, ``rate_hz``, ``smoothing_window_s``; ``load_trajectory(path)`` reads either,
  raising ``TrajectoryFileError`` naming the file and the problem.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray
from uam_common.settings import setting, validate
import yaml

Sample = Tuple[NDArray, NDArray, NDArray]
COLUMNS = ('t', 'qx', 'qy', 'qz')
FORMAT_KEY = 'uam_taught_trajectory'
FORMAT_VERSION = 1
MIN_SAMPLES = 3


class TeachError(ValueError):
    """Teaching cannot produce a trajectory (too few samples, too short)."""


class TrajectoryFileError(ValueError):
    """A trajectory file cannot be used; the message names the file and the problem."""

    def __init__(self, path: Union[str, Path], problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f'{self.path}: {problem}')


# -- smoothing -------------------------------------------------------------------------------
def local_poly(t_src: NDArray, y_src: NDArray, t_eval: NDArray, window_s: float,
               order: int = 3) -> Tuple[NDArray, NDArray, NDArray]:
    """Fit a polynomial of ``order`` around each ``t_eval`` and return value, 1st, 2nd derivative.

    ``t_src`` (n,) strictly increasing s, ``y_src`` (n, k); the fit uses the samples within
    ``window_s / 2`` of the evaluation time, widened to the ``order + 2`` nearest samples if
    the window holds fewer. Returns three (m, k) arrays. On a uniform grid this is the
    Savitzky–Golay filter; zero phase because the window is centred.
    """
    t_src = np.asarray(t_src, dtype=float)
    y_src = np.asarray(y_src, dtype=float)
    t_eval = np.asarray(t_eval, dtype=float)
    if y_src.ndim == 1:
        y_src = y_src[:, None]
    n = t_src.size
    deg = min(int(order), n - 1)
    need = min(n, deg + 2)
    half = 0.5 * float(window_s)
    lo = np.searchsorted(t_src, t_eval - half, side='left')
    hi = np.searchsorted(t_src, t_eval + half, side='right')
    for i in np.flatnonzero(hi - lo < need):  # rare: the ends, gaps in the samples
        te = t_eval[i]
        while hi[i] - lo[i] < need:  # widen towards the nearer remaining sample
            if lo[i] > 0 and (hi[i] >= n or te - t_src[lo[i] - 1] <= t_src[hi[i]] - te):
                lo[i] -= 1
            else:
                hi[i] += 1
    width = int(np.max(hi - lo))
    idx = lo[:, None] + np.arange(width)[None, :]
    mask = idx < hi[:, None]
    idx = np.minimum(idx, n - 1)
    dt = t_src[idx] - t_eval[:, None]
    scale = np.maximum(np.max(np.abs(dt) * mask, axis=1), 1e-9)
    x = dt / scale[:, None]
    vander = x[..., None] ** np.arange(deg + 1)          # (m, width, deg + 1)
    weighted = vander * mask[..., None]
    normal = np.einsum('mkd,mke->mde', weighted, vander)
    rhs = np.einsum('mkd,mkc->mdc', weighted, y_src[idx])
    coef = np.linalg.solve(normal, rhs)                  # (m, deg + 1, k)
    zeros = np.zeros((t_eval.size, y_src.shape[1]))
    value = coef[:, 0, :]
    first = coef[:, 1, :] / scale[:, None] if deg >= 1 else zeros
    second = 2.0 * coef[:, 2, :] / scale[:, None] ** 2 if deg >= 2 else zeros
    return value, first, second


# -- configuration ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TeachConfig:
    """Settings of teaching.

    rate_hz: control rate the trajectory is resampled to (Hz, [1, 1000]); the parameter
        ``control_rate_hz`` of the controller node.
    smoothing_window_s: width of the local polynomial fit (s, [0.001, 10]).
    poly_order: degree of the local polynomial (1..5).
    min_duration_s: shortest trajectory accepted (s, >= 0).
    """

    rate_hz: float = setting(50.0, lo=1.0, hi=1000.0, unit='Hz', param='control_rate_hz',
                             doc='control rate of the tag-loss timer and of taught '
                                 'trajectories')
    smoothing_window_s: float = setting(0.5, lo=1e-3, hi=10.0, unit='s',
                                        param='teach_smoothing_window_s',
                                        doc='local-polynomial smoothing window of the taught '
                                            'trajectory')
    poly_order: int = setting(3, lo=1, hi=5, ros=False,
                              doc='degree of the local polynomial')
    min_duration_s: float = setting(0.5, lo=0.0, hi=1e6, unit='s', ros=False,
                                    doc='shortest trajectory accepted')

    def __post_init__(self) -> None:
        validate(self)


# -- the trajectory --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TaughtTrajectory:
    """A taught ``q*(t)``: samples ``t_s`` (n,) from 0, strictly increasing, ``q`` (n, 3) m.

    ``q*_dot`` and ``q*_ddot`` are the derivatives of a local polynomial fit of width
    ``smoothing_window_s`` through the samples, computed once at construction.
    Raises ``TeachError`` for fewer than 3 samples, non-finite or non-increasing data.
    """

    t_s: NDArray
    q: NDArray
    a_star: Optional[float] = None
    z_star: Optional[float] = None
    source: str = ''
    rate_hz: float = 50.0
    smoothing_window_s: float = 0.5
    poly_order: int = 3
    q_dot: NDArray = field(init=False, repr=False)
    q_ddot: NDArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.array(self.t_s, dtype=float).reshape(-1)
        q = np.array(self.q, dtype=float)
        if q.ndim != 2 or q.shape[1] != 3 or q.shape[0] != t.size:
            raise TeachError(f'q has shape {q.shape}, expected ({t.size}, 3)')
        if t.size < MIN_SAMPLES:
            raise TeachError(f'{t.size} samples, need at least {MIN_SAMPLES}')
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise TeachError('t or q holds NaN or inf')
        if np.any(np.diff(t) <= 0.0):
            k = int(np.argmax(np.diff(t) <= 0.0))
            raise TeachError(f'time is not strictly increasing at sample {k + 1} '
                             f'(t = {t[k]:.6f} then {t[k + 1]:.6f})')
        for name in ('a_star', 'z_star'):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(float(value)) and float(value) > 0):
                raise TeachError(f'{name} = {value!r} must be a finite number > 0')
        t = t - t[0]
        _, qd, qdd = local_poly(t, q, t, self.smoothing_window_s, self.poly_order)
        for name, arr in (('t_s', t), ('q', q), ('q_dot', qd), ('q_ddot', qdd)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def duration_s(self) -> float:
        """Return the length of the trajectory in seconds."""
        return float(self.t_s[-1])

    def sample(self, t_s: float) -> Sample:
        """Return ``(q*, q*_dot, q*_ddot)`` at ``t_s`` s since the start, each shape (3,).

        Before 0 and after ``duration_s`` the end points are held with zero derivatives.
        """
        t_s = float(t_s)
        if not t_s > 0.0:
            return self.q[0].copy(), np.zeros(3), np.zeros(3)
        if t_s >= self.duration_s:
            return self.q[-1].copy(), np.zeros(3), np.zeros(3)
        k = int(np.searchsorted(self.t_s, t_s, side='right')) - 1
        w = (t_s - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
        return tuple((1.0 - w) * a[k] + w * a[k + 1] for a in (self.q, self.q_dot, self.q_ddot))

    def metadata(self) -> Dict[str, Any]:
        """Return the metadata saved with the samples."""
        return {
            'a_star': None if self.a_star is None else float(self.a_star),
            'z_star': None if self.z_star is None else float(self.z_star),
            'source': str(self.source),
            'rate_hz': float(self.rate_hz),
            'smoothing_window_s': float(self.smoothing_window_s),
            'poly_order': int(self.poly_order),
            'duration_s': self.duration_s,
            'samples': int(self.t_s.size),
        }

    def save(self, path: Union[str, Path]) -> Path:
        """Write YAML (``.yaml``/``.yml``) or CSV (``.csv``); raise TrajectoryFileError else."""
        path = Path(path)
        kind = _kind(path)
        meta = self.metadata()
        try:
            if kind == 'yaml':
                doc = {FORMAT_KEY: FORMAT_VERSION, **meta, 'columns': list(COLUMNS),
                       'trajectory': {c: [float(v) for v in col] for c, col in
                                      zip(COLUMNS, [self.t_s, *self.q.T])}}
                path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
            else:
                lines = [f'# {FORMAT_KEY}: {FORMAT_VERSION}']
                lines += [f'# {k}: {"" if v is None else v}' for k, v in meta.items()]
                lines.append(','.join(COLUMNS))
                lines += [f'{t:.6f},{q[0]:.9f},{q[1]:.9f},{q[2]:.9f}'
                          for t, q in zip(self.t_s, self.q)]
                path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
        except OSError as err:
            raise TrajectoryFileError(path, f'cannot write: {err.strerror}') from None
        return path


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in ('.yaml', '.yml'):
        return 'yaml'
    if suffix == '.csv':
        return 'csv'
    raise TrajectoryFileError(path, f'unknown extension {suffix!r}: use .yaml, .yml or .csv')


# -- loading ---------------------------------------------------------------------------------
def _optional_positive(path: Path, name: str, value: Any) -> Optional[float]:
    if value is None or value == '':
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TrajectoryFileError(path, f'{name} = {value!r} is not a number') from None
    if not (math.isfinite(v) and v > 0.0):
        raise TrajectoryFileError(path, f'{name} = {value!r} must be a finite number > 0')
    return v


def _read_yaml(path: Path, text: str) -> Tuple[Dict[str, Any], Dict[str, List[Any]]]:
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise TrajectoryFileError(path, f'not valid YAML: {err}') from None
    if not isinstance(doc, dict):
        raise TrajectoryFileError(path, 'not a trajectory file (top level is not a mapping)')
    cols = doc.get('trajectory')
    if not isinstance(cols, dict):
        raise TrajectoryFileError(path, "no 'trajectory' mapping with columns t, qx, qy, qz")
    return doc, cols


def _read_csv(path: Path, text: str) -> Tuple[Dict[str, Any], Dict[str, List[Any]]]:
    meta: Dict[str, Any] = {}
    rows: List[List[str]] = []
    header: Optional[List[str]] = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith('#'):
            key, sep, value = stripped[1:].partition(':')
            if sep:
                meta[key.strip()] = value.strip()
            continue
        cells = [c.strip() for c in stripped.split(',')]
        if header is None:
            header = cells
            continue
        if len(cells) != len(header):
            raise TrajectoryFileError(path, f'line {lineno}: {len(cells)} values, header has '
                                            f'{len(header)} columns')
        rows.append(cells)
    if header is None:
        raise TrajectoryFileError(path, 'empty: no header row t,qx,qy,qz')
    cols = {name: [r[i] for r in rows] for i, name in enumerate(header)}
    return meta, cols


def load_trajectory(path: Union[str, Path]) -> TaughtTrajectory:
    """Read a trajectory file written by ``TaughtTrajectory.save`` (or by hand).

    Raises ``TrajectoryFileError`` naming the file and the problem: missing file, unknown
    extension, missing column, non-numeric value, NaN/inf, non-monotonic time, too short.
    """
    path = Path(path)
    kind = _kind(path)
    try:
        text = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        raise TrajectoryFileError(path, 'file does not exist') from None
    except (OSError, UnicodeDecodeError) as err:
        raise TrajectoryFileError(path, f'cannot read: {err}') from None
    meta, cols = (_read_yaml if kind == 'yaml' else _read_csv)(path, text)
    missing = [c for c in COLUMNS if c not in cols]
    if missing:
        raise TrajectoryFileError(path, f'missing column(s) {", ".join(missing)} '
                                        f'(need {", ".join(COLUMNS)})')
    arrays = []
    for c in COLUMNS:
        values = cols[c]
        if not isinstance(values, (list, tuple)):
            raise TrajectoryFileError(path, f'column {c} is not a list of numbers')
        try:
            arrays.append(np.array([float(v) for v in values], dtype=float))
        except (TypeError, ValueError):
            raise TrajectoryFileError(path, f'column {c} holds a value that is not a number'
                                      ) from None
    sizes = {a.size for a in arrays}
    if len(sizes) != 1:
        lengths = ', '.join(f'{c} {a.size}' for c, a in zip(COLUMNS, arrays))
        raise TrajectoryFileError(path, f'columns have different lengths ({lengths})')
    t, qx, qy, qz = arrays
    for c, a in zip(COLUMNS, arrays):
        if not np.all(np.isfinite(a)):
            k = int(np.argmin(np.isfinite(a)))
            raise TrajectoryFileError(path, f'column {c} row {k + 1} is {a[k]} (NaN or inf)')
    if t.size < MIN_SAMPLES:
        raise TrajectoryFileError(path, f'too short: {t.size} samples, need at least '
                                        f'{MIN_SAMPLES}')
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise TrajectoryFileError(path, f'time is not strictly increasing at row {k + 2} '
                                        f'(t = {t[k]} then {t[k + 1]})')
    rate = _optional_positive(path, 'rate_hz', meta.get('rate_hz')) or 50.0
    window = _optional_positive(path, 'smoothing_window_s',
                                meta.get('smoothing_window_s')) or 0.5
    order = meta.get('poly_order')
    try:
        order = 3 if order in (None, '') else int(order)
    except (TypeError, ValueError):
        raise TrajectoryFileError(path, f'poly_order = {order!r} is not an integer') from None
    if not 1 <= order <= 5:
        raise TrajectoryFileError(path, f'poly_order = {order} must be in [1, 5]')
    try:
        return TaughtTrajectory(
            t_s=t, q=np.column_stack([qx, qy, qz]),
            a_star=_optional_positive(path, 'a_star', meta.get('a_star')),
            z_star=_optional_positive(path, 'z_star', meta.get('z_star')),
            source=str(meta.get('source') or ''), rate_hz=rate, smoothing_window_s=window,
            poly_order=order)
    except TeachError as err:
        raise TrajectoryFileError(path, str(err)) from None


# -- the teacher -----------------------------------------------------------------------------
class Teacher:
    """Accumulate ``(t_s, q)`` samples while a person moves the UAM; ``finish()`` smooths them.

    ``t_s`` are message header stamps (s); ``q`` image moments (m, V). Samples with NaN/inf
    or a time not after the previous sample are dropped and counted in ``rejected_nan`` /
    ``rejected_order``.
    """

    def __init__(self, config: TeachConfig = TeachConfig()) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget every sample and counter."""
        self._t: List[float] = []
        self._q: List[NDArray] = []
        self.rejected_nan = 0
        self.rejected_order = 0

    @property
    def n_samples(self) -> int:
        """Return the number of accepted samples."""
        return len(self._t)

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last accepted sample (s)."""
        return self._t[-1] - self._t[0] if self._t else 0.0

    def add(self, t_s: float, q: Sequence[float]) -> bool:
        """Add one sample; return False (and count why) if it was rejected."""
        try:
            t = float(t_s)
            qa = np.asarray(q, dtype=float).reshape(3)
        except (TypeError, ValueError):
            self.rejected_nan += 1
            return False
        if not (math.isfinite(t) and np.all(np.isfinite(qa))):
            self.rejected_nan += 1
            return False
        if self._t and t <= self._t[-1]:
            self.rejected_order += 1
            return False
        self._t.append(t)
        self._q.append(qa)
        return True

    def finish(self, a_star: Optional[float] = None, z_star: Optional[float] = None,
               source: str = '') -> TaughtTrajectory:
        """Smooth, resample to ``rate_hz`` and return the trajectory (time from 0).

        Raises ``TeachError`` if fewer than 3 samples or less than ``min_duration_s``.
        """
        cfg = self.config
        if self.n_samples < MIN_SAMPLES:
            raise TeachError(f'{self.n_samples} samples taught, need at least {MIN_SAMPLES}')
        if self.duration_s < max(cfg.min_duration_s, 1e-9):
            raise TeachError(f'taught for {self.duration_s:.3f} s, need at least '
                             f'{cfg.min_duration_s} s')
        t = np.asarray(self._t) - self._t[0]
        q = np.vstack(self._q)
        n_grid = int(math.floor(t[-1] * cfg.rate_hz + 1e-9)) + 1
        grid = np.arange(n_grid) / cfg.rate_hz
        q_grid, _, _ = local_poly(t, q, grid, cfg.smoothing_window_s, cfg.poly_order)
        return TaughtTrajectory(grid, q_grid, a_star=a_star, z_star=z_star, source=source,
                                rate_hz=cfg.rate_hz, smoothing_window_s=cfg.smoothing_window_s,
                                poly_order=cfg.poly_order)
