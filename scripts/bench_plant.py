#!/usr/bin/env python3
"""Print the plant's benchmark (twin_plant.bench.bench_plant): wall time per simulated second.

Usage: scripts/bench_plant.py [--seconds S] [--substeps N] [params files...]
(runs in the project's environment; re-executes itself through scripts/_env.sh if needed).
"""

import os
from pathlib import Path
import sys

here = Path(__file__).resolve().parent
try:
    from twin_plant.bench import main
except ImportError:
    if os.environ.get('TWIN_BENCH_REEXEC'):
        raise
    os.environ['TWIN_BENCH_REEXEC'] = '1'
    os.execvp(
        'bash',
        [
            'bash',
            '-c',
            f'source "{here}/_env.sh" && exec python "$0" "$@"',
            str(Path(__file__).resolve()),
            *sys.argv[1:],
        ],
    )

if __name__ == '__main__':
    raise SystemExit(main())
