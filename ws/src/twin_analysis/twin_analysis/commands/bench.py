"""``twin bench``: performance of the plant, the closed loop and the node graph, side by side."""

from pathlib import Path
import sys


def add_parser(subparsers) -> None:
    bench = subparsers.add_parser('bench', help='real-time factors of the plant (and MuJoCo), '
                                  'the in-process loop and the node graph; DDS latency; FE')
    bench.add_argument('--quick', action='store_true', help='short runs (smoke test)')
    bench.add_argument('--json', type=Path, default=None, metavar='FILE',
                       help='also write the table as JSON')
    bench.set_defaults(func=_bench)


def _bench(args) -> int:
    from twin_analysis.bench import format_table, run_bench, write_json

    if args.json is not None and not args.json.parent.is_dir():
        raise ValueError(f'--json {args.json}: expected an existing directory, found none')
    result = run_bench(args.quick, say=lambda text: print(text, file=sys.stderr, flush=True))
    result['command'] = 'twin bench' + (' --quick' if args.quick else '') + (
        f' --json {args.json}' if args.json else '')
    print(format_table(result))
    if args.json is not None:
        write_json(result, args.json)
    return 0
