"""``twin bench``: performance of the plant, the closed loop and the node graph, side by side."""

import argparse
from pathlib import Path
import sys

from fe_params.solver_backends import CHOICES


def add_parser(subparsers) -> None:
    bench = subparsers.add_parser('bench', help='real-time factors of the plant (and MuJoCo), '
                                  'the in-process loop and the node graph; DDS latency; FE')
    bench.add_argument('--quick', action='store_true', help='short runs (smoke test)')
    bench.add_argument('--json', type=Path, default=None, metavar='FILE',
                       help='also write the table as JSON')
    bench.add_argument('--fe-only', action='store_true',
                       help='only the FE modal benchmark (the parametric arm, mesh to '
                       'frequencies)')
    bench.add_argument('--fe-elements', type=_counts, default=None, metavar='N[,N...]',
                       help='FE element counts, clamped base, 6 modes (default 12000,50000,'
                       '100000; --quick 2000,3000)')
    bench.add_argument('--fe-free', type=_counts, default=None, metavar='N[,N...]',
                       help='FE element counts, free-free, 10 modes (default 100000; --quick '
                       '2000)')
    bench.add_argument('--fe-solver', default='auto', choices=CHOICES,
                       help='FE solver backend (default auto)')
    bench.set_defaults(func=_bench)


def _counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(x) for x in text.split(',') if x.strip())
    except ValueError:
        counts = ()
    if not counts or any(c < 100 for c in counts):
        raise argparse.ArgumentTypeError(f'expected element counts >= 100 separated by '
                                         f'commas, found {text!r}')
    return counts


def _bench(args) -> int:
    from twin_analysis.bench import (
        FULL,
        QUICK,
        format_fe_table,
        format_table,
        machine,
        run_bench,
        run_fe,
        write_json,
    )

    if args.json is not None and not args.json.parent.is_dir():
        raise ValueError(f'--json {args.json}: expected an existing directory, found none')

    def say(text):
        print(text, file=sys.stderr, flush=True)

    p = dict(QUICK if args.quick else FULL)
    if args.fe_elements is not None:
        p['fe_targets'] = args.fe_elements
    if args.fe_free is not None:
        p['fe_free_targets'] = args.fe_free
    if args.fe_only:
        fe, notes = run_fe(p['fe_targets'], p['fe_free_targets'], args.fe_solver, say)
        result = {'fe_modal': fe, 'notes': notes, 'machine': machine()}
        table = format_fe_table(fe, notes, result['machine'])
    else:
        result = run_bench(args.quick, say=say, params=p, fe_solver=args.fe_solver)
        table = format_table(result)
    flags = [('--quick', args.quick), ('--fe-only', args.fe_only),
             (f'--fe-elements {",".join(map(str, p["fe_targets"]))}', args.fe_elements),
             (f'--fe-free {",".join(map(str, p["fe_free_targets"]))}', args.fe_free),
             (f'--fe-solver {args.fe_solver}', args.fe_solver != 'auto'),
             (f'--json {args.json}', args.json)]
    result['command'] = ' '.join(['twin bench'] + [flag for flag, given in flags if given])
    print(table)
    if args.json is not None:
        write_json(result, args.json)
    if result.get('errors'):
        print(f'twin bench: {len(result["errors"])} measurement(s) below their resolution '
              '(see ERROR lines); no figure was reported for them', file=sys.stderr)
        return 1
    return 0
