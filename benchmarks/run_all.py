"""Run every ``benchmarks/bench_*.py`` in turn and print their figures (``make bench``).

Each benchmark runs in its own interpreter (the one running this script); its output is
passed through. A benchmark that crashes is reported with its exit code; this script
still exits 0 (benchmarks report, tests assert).
"""

import pathlib
import subprocess
import sys
import time


def main() -> int:
    """Run the benchmarks; return 0."""
    here = pathlib.Path(__file__).resolve().parent
    scripts = sorted(here.glob('bench_*.py'))
    for script in scripts:
        print(f'=== {script.name}', flush=True)
        t0 = time.monotonic()
        code = subprocess.call([sys.executable, str(script)], cwd=str(here.parent))
        note = '' if code == 0 else f'   FAILED with exit code {code}'
        print(f'=== {script.name}: {time.monotonic() - t0:.1f} s{note}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
