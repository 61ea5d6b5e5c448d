"""``uam-teach``: make a taught-trajectory file from a recorded teaching flight.

    uam-teach --from-bag DIR -o traj.yaml [--topic image_moments] [--start S] [--end S]
              [--rate HZ] [--window S] [--params config/image_moments.yaml]
              [--a-star PX2] [--z-star M]

Reads the image moments ``q`` (geometry_msgs/Vector3Stamped, frame ``virtual_camera``)
from the bag, timed by their header stamps; ``--start``/``--end`` are seconds after the
first sample. The samples go through the same ``uam_control.teach.Teacher`` as the
controller's ``controller/teach`` service (smoothing, resampling to ``--rate``), and the
result is written as YAML or CSV (by the extension of ``-o``). ``a*`` and ``z*`` come from
``--a-star``/``--z-star`` or from the image_moments parameter file given with ``--params``
(``a_star_px2`` = 0 there means ``2 c^2 s^2 / z*^2``). Ordinary mistakes print one line and
exit with code 2.
"""

import argparse
import math
from pathlib import Path
import sys
from typing import List, Optional, Tuple

from uam_bag.errors import BagError
from uam_bag.reader import read_bag
from uam_common.errors import ConfigError
from uam_common.settings import find_node_parameters
from uam_control.teach import TeachConfig, Teacher, TeachError, TrajectoryFileError
import yaml

EXIT_USAGE = 2
Q_TYPE = 'geometry_msgs/msg/Vector3Stamped'


class UsageError(ValueError):
    """A command-line value is wrong."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='uam-teach', description=__doc__.split('\n\n')[0])
    p.add_argument('--from-bag', required=True, metavar='DIR', help='recorded teaching flight')
    p.add_argument('-o', '--output', required=True, help='trajectory file (.yaml or .csv)')
    p.add_argument('--topic', default='image_moments', help='q topic (default image_moments)')
    p.add_argument('--start', type=float, default=None, help='s after the first sample')
    p.add_argument('--end', type=float, default=None, help='s after the first sample')
    p.add_argument('--rate', type=float, default=50.0, help='control rate in Hz (default 50)')
    p.add_argument('--window', type=float, default=0.5,
                   help='smoothing window in s (default 0.5)')
    p.add_argument('--params', default=None, help='image_moments parameter file for a*, z*')
    p.add_argument('--a-star', type=float, default=None, help='taught a* (px^2)')
    p.add_argument('--z-star', type=float, default=None, help='taught z* (m)')
    p.add_argument('--force', action='store_true', help='overwrite an existing output file')
    return p


def stars_from_params(path: str) -> Tuple[Optional[float], Optional[float]]:
    """Return ``(a*, z*)`` from an image_moments parameter file; raise UsageError if bad."""
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
        params = find_node_parameters(doc, 'image_moments')
        if params is None:
            raise KeyError('image_moments')
        z_star = float(params['z_star_m'])
        a_star = float(params.get('a_star_px2', 0.0))
        if a_star == 0.0:
            c, s = float(params['focal_px']), float(params['tag_size_m'])
            a_star = 2.0 * c * c * s * s / (z_star * z_star)
    except FileNotFoundError:
        raise UsageError(f'{path}: parameter file does not exist') from None
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, ZeroDivisionError) as err:
        raise UsageError(f'{path}: not an image_moments parameter file ({err!r})') from None
    return a_star, z_star


def teach_from_bag(bag: str, topic: str = 'image_moments', start_s: Optional[float] = None,
                   end_s: Optional[float] = None, config: TeachConfig = TeachConfig(),
                   a_star: Optional[float] = None, z_star: Optional[float] = None):
    """Return ``(TaughtTrajectory, Teacher)`` from the q samples of ``topic`` in ``bag``."""
    teacher = Teacher(config)
    t_first = None
    n_read = 0
    for name, _, msgtype, msg in read_bag(bag, [topic]):
        if msgtype != Q_TYPE:
            raise BagError(bag, f'topic {name} has type {msgtype}, expected {Q_TYPE}')
        n_read += 1
        t_s = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if t_first is None:
            t_first = t_s
        rel = t_s - t_first
        if (start_s is not None and rel < start_s) or (end_s is not None and rel > end_s):
            continue
        teacher.add(t_s, (msg.vector.x, msg.vector.y, msg.vector.z))
    if n_read == 0:
        raise BagError(bag, f'topic {topic} has no messages')
    source = f'bag {Path(bag).resolve()} topic {topic}'
    if start_s is not None or end_s is not None:
        source += f' window [{start_s}, {end_s}] s'
    return teacher.finish(a_star=a_star, z_star=z_star, source=source), teacher


def main(argv: Optional[List[str]] = None) -> int:
    """Run ``uam-teach``; return the exit code (0 ok, 2 ordinary mistake)."""
    args = _parser().parse_args(argv)
    try:
        for name in ('start', 'end'):
            value = getattr(args, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise UsageError(f'--{name} = {value} must be >= 0')
        if args.start is not None and args.end is not None and args.end <= args.start:
            raise UsageError(f'--end {args.end} must be after --start {args.start}')
        out = Path(args.output)
        if out.suffix.lower() not in ('.yaml', '.yml', '.csv'):
            raise UsageError(f'{out}: output must end in .yaml, .yml or .csv')
        if out.exists() and not args.force:
            raise UsageError(f'{out}: exists already (use --force to overwrite)')
        a_star, z_star = stars_from_params(args.params) if args.params else (None, None)
        a_star = args.a_star if args.a_star is not None else a_star
        z_star = args.z_star if args.z_star is not None else z_star
        config = TeachConfig(rate_hz=args.rate, smoothing_window_s=args.window)
        traj, teacher = teach_from_bag(args.from_bag, args.topic, args.start, args.end,
                                       config, a_star, z_star)
        traj.save(out)
    except (UsageError, BagError, TrajectoryFileError, ConfigError) as err:
        print(f'uam-teach: error: {err}', file=sys.stderr)
        return EXIT_USAGE
    except TeachError as err:
        print(f'uam-teach: error: {args.from_bag}: {err}', file=sys.stderr)
        return EXIT_USAGE
    print(f'wrote {out}: {traj.t_s.size} samples at {traj.rate_hz:g} Hz, '
          f'{traj.duration_s:.3f} s, from {teacher.n_samples} q samples '
          f'({teacher.rejected_nan} NaN and {teacher.rejected_order} out-of-order rejected)',
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
