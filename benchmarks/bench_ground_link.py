"""Benchmark: the whole paper_sim with the ground station on the other end of a radio link.

Two network namespaces joined by a veth pair (``uam_sim.bringup.netns``), the vehicle's
graph on one, the ground's recorder, ``MissionClient`` and listener on the other
(``uam_sim.bringup.ground_trial``; the layout of docs/deploy.md). Per case one flight and
one line of figures: the vehicle's final mode, fez and image -> ``cmd/force`` p50 / p99 of
the vehicle's bag, frames without a command in it, what the ground recorded, the bytes
each end sent, how fast the ground's ``controller/start`` was answered, and after a cut
how long the ground waited for ``fcu/state`` and for the vehicle's current mode.

    python benchmarks/bench_ground_link.py [--cases reference,limited,cut] [--rate 2mbit]
                                           [--limit-block S] [--cut-at S] [--keep-after S]
                                           [--ground-images] [--out DIR]

``--ground-images``: the ground records camera/image_raw too (what docs/deploy.md says it
must not do over the radio). Needs root and iproute2; without them it says why and exits 0,
as it does for a failed flight (benchmarks report, tests assert).
"""

import argparse
import pathlib
import sys
import tempfile


def main(argv=None) -> int:
    """Fly the cases and print their figures; return 0."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cases', default='reference,limited,cut')
    ap.add_argument('--rate', default='2mbit', help='tbf rate of the limited case')
    ap.add_argument('--limit-block', type=float, default=None, metavar='S',
                    help='lift and put back the limit every S s from the start on (the '
                    'test: 4), so that p99 with and without it are of the same flight')
    ap.add_argument('--ground-images', action='store_true',
                    help='the ground records camera/image_raw too')
    ap.add_argument('--cut-at', type=float, default=2.0,
                    help='the cut begins this many s into SLIDING (default 2; 7 puts the '
                    'SLIDING -> RETREAT transition inside it)')
    ap.add_argument('--keep-after', type=float, default=None,
                    help='keep the vehicle graph up until SLIDING + this + 10 s (a late cut)')
    ap.add_argument('--scenario', default='paper_sim')
    ap.add_argument('--out', default=None, help='keep the bags and logs in DIR')
    args = ap.parse_args(argv)

    from uam_sim.bringup.ground_trial import fly_over_link, GROUND_EXCLUDE, TrialError
    from uam_sim.bringup.netns import GroundLink, unavailable_reason
    from uam_sim.eval.link_eval import link_figures, WINDOW_AFTER_S
    from uam_sim.world.scenario import load_scenario

    reason = unavailable_reason()
    if reason is not None:
        print(f'bench_ground_link: not run: {reason}')
        return 0
    scn = load_scenario(args.scenario)
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix='bench_ground_link_'))
    exclude = None if args.ground_images else GROUND_EXCLUDE
    print(f'ground records: --all{"" if exclude is None else f" -x {exclude!r}"}; '
          f'bags and logs in {out}', flush=True)
    for case in args.cases.split(','):
        with GroundLink() as link:
            try:
                res = fly_over_link(link, case, args.scenario, out / case, rate=args.rate,
                                    cut_at_s=args.cut_at, keep_after_s=args.keep_after,
                                    ground_exclude=exclude, limit_block_s=args.limit_block)
            except TrialError as err:
                print(f'{case}: failed: {str(err).splitlines()[0]}', flush=True)
                continue
        print(res.figures(), flush=True)
        try:
            windows = res.link_windows if case == 'cut' or args.limit_block else None
            fig = link_figures(res.vehicle_bag, res.ground_bag, scn, windows,
                               WINDOW_AFTER_S if case == 'cut' else 0.0)
            print(f'{case:<9} {fig.line()}', flush=True)
        except ValueError as err:     # BagError, MetricsError: a flight that never slid
            print(f'{case:<9} not judged: {err} (modes {res.modes})', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
