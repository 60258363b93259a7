"""``twin experiment paper`` and ``twin analyze``: the paper's runs through the node graph,
and the metrics, figures and report of recorded bags."""

import argparse
import json
from pathlib import Path
import re
import shlex
import sys
import time

# Only what argparse needs at registration; the cores are imported when a command runs.
SCENARIOS = ('no_load', 'payload_light', 'payload', 'disturbance')
SETS = ('paper_as_printed', 'paper_self_consistent')
CONTROLLERS = ('conventional', 'regression')


def _names(text: str) -> list[str]:
    return [n for n in text.replace(',', ' ').split() if n]


def add_parser(subparsers) -> None:
    experiment = subparsers.add_parser(
        'experiment',
        help="the paper's experiments through the node graph: bags, metrics, figures, report",
    )
    experiment.add_argument('name', choices=('paper',), help='the experiment (paper: Sec. 4)')
    experiment.add_argument(
        '--out',
        type=Path,
        required=True,
        metavar='DIR',
        help='output directory (report.md, metrics.json, figures/, bags/)',
    )
    experiment.add_argument(
        '--duration', type=float, default=5.0, metavar='S', help='sim seconds per run (default 5)'
    )
    experiment.add_argument(
        '--scenarios',
        type=_names,
        default=list(SCENARIOS),
        metavar='LIST',
        help=f'comma-separated (default {",".join(SCENARIOS)})',
    )
    experiment.add_argument(
        '--sets',
        type=_names,
        default=list(SETS),
        metavar='LIST',
        help=f'parameter sets, comma-separated (default {",".join(SETS)})',
    )
    experiment.add_argument(
        '--controllers',
        type=_names,
        default=list(CONTROLLERS),
        metavar='LIST',
        help=f'comma-separated (default {",".join(CONTROLLERS)})',
    )
    experiment.add_argument(
        '--force', action='store_true', help='replace existing runs in DIR/bags'
    )
    experiment.set_defaults(func=_experiment)

    analyze = subparsers.add_parser(
        'analyze',
        help='metrics, figures and a report of recorded '
        'bags (twin launch --record or twin experiment)',
    )
    analyze.add_argument('bags', type=Path, nargs='+', metavar='BAG')
    analyze.add_argument(
        '--out',
        type=Path,
        required=True,
        metavar='DIR',
        help='output directory (report.md, metrics.json, figures/)',
    )
    analyze.set_defaults(func=_analyze)


def write_analysis(
    bags: list[Path], out: Path, command: str, wall_s: float | None = None, notes: list[str] = ()
) -> dict:
    """Load the bags, write DIR/metrics.json, DIR/figures/*.png and DIR/report.md."""
    from twin_analysis.analysis import analyze_runs, load_run
    from twin_analysis.figures import experiment_figures
    from twin_analysis.report import build_report, software_versions

    runs = [load_run(bag) for bag in bags]
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        raise ValueError(f'bags: expected distinct run names, found {names}')
    analysis = analyze_runs(runs)
    out.mkdir(parents=True, exist_ok=True)
    versions = software_versions()
    (out / 'metrics.json').write_text(
        json.dumps({'command': command, 'software': versions, **analysis}, indent=1) + '\n'
    )
    figures = experiment_figures(runs, out / 'figures')
    text = build_report(
        analysis, figures, out, versions=versions, command=command, wall_s=wall_s, notes=notes
    )
    (out / 'report.md').write_text(text)
    print(
        f'wrote {out / "report.md"}, {out / "metrics.json"} and {len(figures)} figures in '
        f'{out / "figures"}',
        file=sys.stderr,
    )
    return analysis


def _command_line() -> str:
    return 'twin ' + ' '.join(shlex.quote(a) for a in sys.argv[1:])


def _experiment(args: argparse.Namespace) -> int:
    from twin_common.output_paths import writable_dir
    from twin_common.params_file import ParamsError
    from twin_description.structure import package_config

    from twin_analysis.experiment import plan_runs, run_dir, run_experiment

    def _shipped(name: str) -> bool:
        try:
            return package_config(name).exists()
        except ParamsError:
            return False

    writable_dir(args.out, '--out')  # before minutes of runs
    started = time.monotonic()
    missing = [s for s in args.sets if s in SETS and not _shipped(s)]
    for name in missing:
        print(
            f'[twin experiment] parameter set {name}: its params file is not shipped; '
            f'its runs are skipped',
            file=sys.stderr,
        )
    sets = [s for s in args.sets if s not in missing]
    runs = plan_runs(args.scenarios, sets, args.controllers)
    records = run_experiment(args.out, runs, args.duration, args.force)
    bags = [run_dir(args.out, spec) / 'bag' for spec in runs]
    unrecorded = [r for r, bag in zip(records, bags, strict=True) if not bag.exists()]
    bags = [bag for bag in bags if bag.exists()]
    notes = [
        f'{r["run"]}: {r["status"]}'
        + (f' at t = {r["diverged_at_s"]:.3f} s' if 'diverged_at_s' in r else '')
        + (f' ({r["message"]})' if r.get('message') else '')
        for r in records
        if r['status'] != 'complete' and r not in unrecorded
    ]
    notes += [
        f'{r["run"]}: first attempt failed ({r["first_attempt"]}); the run was repeated '
        f'once, the second attempt is the one reported ({r["status"]})'
        for r in records
        if r.get('first_attempt') and r not in unrecorded
    ]
    causes: dict[str, tuple[str, list[str]]] = {}
    for r in unrecorded:  # one note per cause (the end of the error text), e.g. a bad file
        cause = re.sub(r'\[\d+\.\d+\] ', '', r.get('message', ''))
        causes.setdefault(cause[-150:], (cause, []))[1].append(r['run'])
    for cause, names in causes.values():
        notes.append(
            f'{len(names)} run(s) recorded no bag, the graph did not start (twice): '
            f'{cause}. Runs: {", ".join(names)}; logs in '
            f'{args.out / "bags" / names[0] / "bag.logs"} and alike'
        )
    notes += [f'parameter set {name}: not run, its params file is not shipped' for name in missing]
    if not bags:
        raise ValueError(
            f'{args.out}: expected at least one recorded run, found none '
            f'(see the logs under {args.out / "bags"})'
        )
    write_analysis(bags, args.out, _command_line(), None, notes)
    wall = time.monotonic() - started
    # the report states the whole wall time, graph runs and analysis
    text = (
        (args.out / 'report.md')
        .read_text()
        .replace(
            f'Produced by `{_command_line()}`.',
            f'Produced by `{_command_line()}` in {wall:.0f} s wall time ({len(runs)} runs).',
            1,
        )
    )
    (args.out / 'report.md').write_text(text)
    print(
        f'[twin experiment] {len(runs)} runs, {sum(r["status"] == "complete" for r in records)}'
        f' complete, in {wall:.0f} s wall; report {args.out / "report.md"}',
        file=sys.stderr,
    )
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from twin_common.output_paths import writable_dir

    writable_dir(args.out, '--out')
    write_analysis(list(args.bags), args.out, _command_line())
    return 0
