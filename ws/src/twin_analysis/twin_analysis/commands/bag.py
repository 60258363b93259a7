"""``twin bag verify | recover``: check a bag end to end; rebuild one whose recorder died."""

import json
from pathlib import Path
import sys


def add_parser(subparsers) -> None:
    bag = subparsers.add_parser(
        'bag', help='verify a bag (CRCs, counts, stamps) or recover one whose recorder was killed'
    )
    commands = bag.add_subparsers(dest='bag_command', required=True, metavar='ACTION')
    verify = commands.add_parser(
        'verify',
        help='CRCs, counts against metadata.yaml, stamps '
        'monotonic per topic; exit 1 when any check fails',
    )
    verify.add_argument('bag', type=Path)
    verify.add_argument('--json', action='store_true', help='machine-readable output')
    verify.set_defaults(func=_verify)
    recover = commands.add_parser(
        'recover',
        help='rebuild an unclosed bag (killed recorder) '
        'from its closed chunks, with metadata.yaml',
    )
    recover.add_argument('bag', type=Path)
    recover.add_argument(
        '--out',
        type=Path,
        default=None,
        metavar='DIR',
        help='write the recovered bag here (default: in place, the '
        'original storage file kept as <name>.unclosed)',
    )
    recover.set_defaults(func=_recover)


def _verify(args) -> int:
    from twin_bringup.bag_verify import format_report, verify_bag

    report = verify_bag(args.bag)
    print(json.dumps(report.as_dict(), indent=2) if args.json else format_report(report))
    return 0 if report.ok else 1


def _recover(args) -> int:
    from twin_bringup.bag_recover import recover_bag

    result = recover_bag(args.bag, args.out)
    print(
        f'[twin bag] recovered {result.messages} messages into {result.bag}'
        + (f' (original kept as {result.kept})' if result.kept else '')
    )
    for topic, count in sorted(result.counts.items()):
        print(f'  {topic}: {count}')
    if result.dropped_chunks:
        print(
            f'[twin bag] dropped {len(result.dropped_chunks)} damaged chunks: '
            + '; '.join(result.dropped_chunks),
            file=sys.stderr,
        )
    return 0
