"""``twin bench``: performance of the plant, the closed loop and the node graph, side by side."""

import argparse
from pathlib import Path
import sys

from fe_params.solver_backends import CHOICES

from twin_analysis.robot_args import add_robot_arguments, robot_from_args


def add_parser(subparsers) -> None:
    bench = subparsers.add_parser(
        'bench',
        help='real-time factors of the plant (and MuJoCo), '
        'the in-process loop and the node graph; DDS latency; FE',
    )
    bench.add_argument('--quick', action='store_true', help='short runs (smoke test)')
    bench.add_argument(
        '--json', type=Path, default=None, metavar='FILE', help='also write the table as JSON'
    )
    bench.add_argument(
        '--fe-only',
        action='store_true',
        help='only the FE modal benchmark (the parametric arm, mesh to frequencies)',
    )
    bench.add_argument(
        '--fe-elements',
        type=_counts,
        default=None,
        metavar='N[,N...]',
        help='FE element counts, clamped base, 6 modes (default 12000,50000,100000; --quick 2000)',
    )
    bench.add_argument(
        '--fe-free',
        type=_counts,
        default=None,
        metavar='N[,N...]',
        help='FE element counts, free-free, 10 modes (default 100000; --quick 2000)',
    )
    bench.add_argument(
        '--fe-solver', default='auto', choices=CHOICES, help='FE solver backend (default auto)'
    )
    add_robot_arguments(bench)
    bench.set_defaults(func=_bench)


def _counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(x) for x in text.split(',') if x.strip())
    except ValueError:
        counts = ()
    if not counts or any(c < 100 for c in counts):
        raise argparse.ArgumentTypeError(
            f'expected element counts >= 100 separated by commas, found {text!r}'
        )
    return counts


def _robot_bench(args, robot) -> int:
    """``twin bench --robot``: the plant, the in-process loop and the lockstep graph of
    that arm (real-time factors; the paper arm's full table is ``twin bench``)."""
    import json
    import os

    from twin_bringup.scenarios import param_files

    from twin_analysis.bench import FULL, QUICK, bench_graph, bench_inprocess, bench_plant_layer

    p = QUICK if args.quick else FULL
    files = param_files(None, 'no_load', (), robot)
    # The graph first: a launcher started in this process after the in-process runs
    # stalled at tick 1 here (not understood yet; the full table runs it the same way).
    rows = {
        'graph': bench_graph(p['graph_s'], record=False, param_files=files),
        'plant': bench_plant_layer(p['plant_s'], files, repeats=1),
        'inprocess': bench_inprocess(p['inprocess_s'], files, repeats=1),
    }
    result = {
        'robot': robot[1].robot,
        'joints': robot[1].n_joints,
        'load_average': os.getloadavg()[0],
        **{f'{name}_rtf': row['rtf'] for name, row in rows.items()},
    }
    print(json.dumps(result, indent=1))
    if args.json is not None:
        from twin_common.atomic_files import write_json_atomic

        write_json_atomic(args.json, result)
    return 0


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
    robot = robot_from_args(args)
    if robot is not None:
        return _robot_bench(args, robot)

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
    flags = [
        ('--quick', args.quick),
        ('--fe-only', args.fe_only),
        (f'--fe-elements {",".join(map(str, p["fe_targets"]))}', args.fe_elements),
        (f'--fe-free {",".join(map(str, p["fe_free_targets"]))}', args.fe_free),
        (f'--fe-solver {args.fe_solver}', args.fe_solver != 'auto'),
        (f'--json {args.json}', args.json),
    ]
    result['command'] = ' '.join(['twin bench'] + [flag for flag, given in flags if given])
    print(table)
    if args.json is not None:
        write_json(result, args.json)
    if result.get('errors'):
        print(
            f'twin bench: {len(result["errors"])} measurement(s) below their resolution '
            '(see ERROR lines); no figure was reported for them',
            file=sys.stderr,
        )
        return 1
    return 0
